"""Patient presets: the validated file schema with migrations, the store on disk (safe names, atomic writes,
history) and how a preset becomes a loop configuration (docs/presets.md).
"""
