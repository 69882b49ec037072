"""exoffc_core: adaptive assist-as-needed force-field control of a hip-knee exoskeleton.

A library a researcher can script without the GUI. Conventions (frames, signs, angles) are
stated once in ``exoffc_core.conventions``; equations follow FORMULATION.md (the paper's
equation numbers in each docstring).

    from exoffc_core import LegParams, LegModel, GaitPath, FieldGains, AdaptiveFFC
    leg = LegModel(LegParams())
    path = GaitPath.normative(l1=0.494, l2=0.405)
    ctrl = AdaptiveFFC(path, l1=0.494, l2=0.405, gains=FieldGains())
    tau = ctrl.step(q, qd, dt)
"""

from .adaptive import ControlOutput, ControlSettings, control_law, path_regressor
from .controller import AdaptiveFFC
from .errors import ExoffcError, GainSetNotAllowed, InvalidParameter, PathError
from .force_field import force_field
from .gains import AdaptationGains, FieldGains, check_sampled
from .gait_path import GaitPath, PathProjection
from .leg_model import LegModel, LegParams
from .path_geometry import Regularization, RegularizationReport
from .results import SimulationResult
from .simulation import simulate_continuous, simulate_sampled

__all__ = [
    "AdaptationGains",
    "AdaptiveFFC",
    "ControlOutput",
    "ControlSettings",
    "ExoffcError",
    "FieldGains",
    "GainSetNotAllowed",
    "GaitPath",
    "InvalidParameter",
    "LegModel",
    "LegParams",
    "PathError",
    "PathProjection",
    "Regularization",
    "RegularizationReport",
    "SimulationResult",
    "check_sampled",
    "control_law",
    "force_field",
    "path_regressor",
    "simulate_continuous",
    "simulate_sampled",
]
