"""Shared fixtures: the Table 1 leg and the default regularized reference path (built once per session);
figures a test records (``record_property``) reported as plain Python numbers."""

from __future__ import annotations

import numpy as np
import pytest

from exoffc_core import GaitPath, LegModel


@pytest.fixture(scope="session")
def leg() -> LegModel:
    return LegModel()


@pytest.fixture(scope="session")
def path() -> GaitPath:
    return GaitPath.normative()


def _plain(value: object) -> object:
    """numpy scalars and arrays, also inside lists and tuples, as Python numbers and lists: a pytest-xdist
    worker sends its reports as plain data, and ``round`` of a numpy float is still one."""
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    report.user_properties = [(name, _plain(value)) for name, value in report.user_properties]
    return report
