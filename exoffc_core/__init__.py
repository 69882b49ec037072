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

from . import commands
from .adaptive import ControlOutput, ControlSettings, control_law, path_regressor
from .anthropometry import Anthropometry
from .control_loop import ControlLoop, FakeClock, MonotonicClock
from .controller import AdaptiveFFC
from .errors import ExoffcError, GainSetNotAllowed, InvalidParameter, PathError
from .force_field import force_field
from .gains import AdaptationGains, FieldGains, check_sampled
from .gait_path import GaitPath, PathProjection
from .leg_model import LegModel, LegParams
from .loop_process import InThreadClient, LoopConfig, ProcessClient, build_loop
from .metrics import CycleMetrics, CycleTracker
from .path_geometry import Regularization, RegularizationReport
from .patient import PatientModel, SimulatedPatient
from .plant import Plant, PlantState, SimulatedLeg, check_plant
from .recording import Recorder, load_recording
from .results import SimulationResult
from .simulation import simulate_continuous, simulate_sampled
from .telemetry import Telemetry, TelemetryRing
from .velocity import VelocityEstimator

__all__ = [
    "AdaptationGains",
    "AdaptiveFFC",
    "Anthropometry",
    "ControlLoop",
    "ControlOutput",
    "ControlSettings",
    "CycleMetrics",
    "CycleTracker",
    "ExoffcError",
    "FakeClock",
    "FieldGains",
    "GainSetNotAllowed",
    "GaitPath",
    "InThreadClient",
    "InvalidParameter",
    "LegModel",
    "LegParams",
    "LoopConfig",
    "MonotonicClock",
    "PathError",
    "PathProjection",
    "PatientModel",
    "Plant",
    "PlantState",
    "ProcessClient",
    "Recorder",
    "Regularization",
    "RegularizationReport",
    "SimulatedLeg",
    "SimulatedPatient",
    "SimulationResult",
    "Telemetry",
    "TelemetryRing",
    "VelocityEstimator",
    "build_loop",
    "check_plant",
    "check_sampled",
    "commands",
    "control_law",
    "force_field",
    "load_recording",
    "path_regressor",
    "simulate_continuous",
    "simulate_sampled",
]
