"""The leg and the path it should walk: kinematics, dynamics parameters, anthropometry, normative gait data and the
regularized reference path (docs/path.md). Pure functions and frozen models; no state, no time.
"""
