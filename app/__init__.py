"""exoffc dashboard (viser). Empty for now: the dashboard is built on top of ``exoffc_core``."""
