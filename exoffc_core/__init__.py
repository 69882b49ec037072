"""exoffc_core: adaptive assist-as-needed force-field control of a hip-knee exoskeleton.

A library a researcher can script without the GUI. Conventions (frames, signs, angles) are
stated once in ``exoffc_core.conventions``; equations follow docs/formulation.md (the paper's
equation numbers in each docstring).

    from exoffc_core import LegParams, LegModel, GaitPath, FieldGains, AdaptiveFFC
    leg = LegModel(LegParams())
    path = GaitPath.normative(l1=0.494, l2=0.405)
    ctrl = AdaptiveFFC(path, l1=0.494, l2=0.405, gains=FieldGains())
    tau = ctrl.step(q, qd, dt)
"""

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.force_field import force_field
from exoffc_core.control.gains import AdaptationGains, FieldGains, check_sampled
from exoffc_core.control.law import ControlOutput, ControlSettings, control_law, path_regressor
from exoffc_core.control.velocity import VelocityEstimator
from exoffc_core.errors import ExoffcError, GainSetNotAllowed, InvalidParameter, PathError
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.model.gait_path import GaitPath, PathProjection
from exoffc_core.model.leg_model import LegModel, LegParams
from exoffc_core.model.path_geometry import Regularization, RegularizationReport
from exoffc_core.plant import NoDevice, Plant, PlantCapabilities, PlantState, check_plant
from exoffc_core.runtime import commands
from exoffc_core.runtime.loop import ControlLoop, FakeClock, MonotonicClock
from exoffc_core.runtime.metrics import CycleMetrics, CycleTracker
from exoffc_core.runtime.process import InThreadClient, LoopConfig, ProcessClient, build_loop
from exoffc_core.runtime.recording import Recorder
from exoffc_core.runtime.recording_file import load_recording
from exoffc_core.runtime.telemetry import Telemetry, TelemetryRing
from exoffc_core.sim.patient import PatientModel, SimulatedPatient
from exoffc_core.sim.results import SimulationResult
from exoffc_core.sim.simulated_leg import SimulatedLeg
from exoffc_core.sim.simulation import simulate_continuous, simulate_sampled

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
    "NoDevice",
    "PathError",
    "PathProjection",
    "PatientModel",
    "Plant",
    "PlantCapabilities",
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
