"""The exoskeleton's own mechanical limits: what the drives may be asked for and the joints' range.

Host-side limits (a preset's, the supervisor's) must lie inside these; the emulator stands in
for a device with exactly these limits unless told otherwise.
"""

from __future__ import annotations

DEVICE_TORQUE_LIMIT = (100.0, 100.0)
"""[N·m] (hip, knee): the most the device's drives may be asked for; a preset's limits lie inside."""
DEVICE_RANGE_DEG = ((90.0, 270.0), (0.0, 120.0))
"""[deg] (q1, q2): the device's mechanical range of motion; a preset's ranges lie inside."""
