"""The dashboard's logic, no GUI handles: the session, settings checks, presets, studies, loop processes."""
