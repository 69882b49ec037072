"""The dashboard's per-browser panels: the main panel with its tabs, presets, hardware, studies."""
