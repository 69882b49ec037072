"""Shared fixtures: the Table 1 leg and the default regularized reference path (built once per session)."""

from __future__ import annotations

import pytest

from exoffc_core import GaitPath, LegModel


@pytest.fixture(scope="session")
def leg() -> LegModel:
    return LegModel()


@pytest.fixture(scope="session")
def path() -> GaitPath:
    return GaitPath.normative()
