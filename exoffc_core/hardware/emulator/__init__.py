"""A device emulator: the simulated leg behind the wire protocol, its fault injection and its command line
(``exoffc emulate``; ``python -m exoffc_core.hardware.emulator``).
"""
