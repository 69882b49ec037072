"""The exoskeleton over UDP: the pure wire codec and frames, the session handshake, the ``HardwareLink`` plant,
its link-quality meters, and the device emulator (docs/hardware.md, docs/hardware-protocol.md).
"""
