"""exoffc_core (placeholder)."""
