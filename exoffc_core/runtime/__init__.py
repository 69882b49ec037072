"""The running session: clocks, commands, the telemetry ring, per-cycle metrics, recordings, the fixed-rate
``ControlLoop`` and the process that hosts it (docs/loop.md).
"""
