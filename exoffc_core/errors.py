"""Exceptions raised by exoffc at its boundaries (constructors, file loading, CLI)."""

from __future__ import annotations


class ExoffcError(Exception):
    """Base class of every error exoffc raises on purpose."""


class InvalidParameter(ExoffcError, ValueError):
    """A parameter, gain or setting is out of its allowed range."""


class PathError(ExoffcError, ValueError):
    """A desired path (data file or custom CSV) is malformed or not a closed loop."""


class GainSetNotAllowed(ExoffcError, ValueError):
    """A gain set was asked to run where it is not stable (e.g. stiff paper gains at 1 kHz)."""


class SimulationFailed(ExoffcError, RuntimeError):
    """The ODE solver could not integrate the closed loop (e.g. a gain set far too stiff for it)."""
