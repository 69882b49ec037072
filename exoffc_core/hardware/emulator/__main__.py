"""``python -m exoffc_core.hardware.emulator``: the same as ``exoffc emulate``."""

from exoffc_core.hardware.emulator.cli import main

raise SystemExit(main())
