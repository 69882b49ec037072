"""The one step between the controller and the actuators: limits, faults, ``supervise`` (pure, vectorized),
the per-loop ``LoopSupervisor`` and its non-blocking fault log (docs/safety.md).
"""
