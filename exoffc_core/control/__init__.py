"""The controller: gains, the tunnel force field, the one control law with its adaptation, ramps, the stateful
``AdaptiveFFC`` that holds â and the q̇ estimator (docs/control-law.md, docs/formulation.md).
"""
