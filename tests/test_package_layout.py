"""The installed packages: ``exoffc_core`` and the dashboard, whose folder is ``app/`` and whose package is
``exoffc_app`` (a top-level ``app`` would clash with any other project's)."""

from __future__ import annotations

import importlib
import re
import tomllib
from pathlib import Path

import exoffc_app

ROOT = Path(__file__).resolve().parents[1]
FOLDER_OF = {"exoffc_core": ROOT / "exoffc_core", "exoffc_app": ROOT / "app"}


def folder_packages() -> set[str]:
    out = set()
    for name, top in FOLDER_OF.items():
        for init in top.rglob("__init__.py"):
            out.add(".".join([name, *init.parent.relative_to(top).parts]))
    return out


def test_pyproject_lists_every_package_folder_and_maps_app_to_exoffc_app() -> None:
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert set(setuptools["packages"]) == folder_packages() | {"exoffc_core.data"}, "every package, and the data"
    assert setuptools["package-data"]["exoffc_core.data"] == ["*.csv", "*.md"]
    extra = {"exoffc_app": ["static/*.html"]}  # the patient's screen's page (patient_page.page_html)
    for package, folder in FOLDER_OF.items():
        assert setuptools["package-data"][package] == ["py.typed", *extra.get(package, [])], package
        assert (folder / "py.typed").exists(), package
    assert (ROOT / "app" / "static" / "patient.html").is_file()
    assert setuptools["package-dir"] == {"exoffc_app": "app"}


def test_no_source_imports_the_dashboard_by_its_folder_name() -> None:
    """``import app`` works from the repository's root only, and would load each module a second time
    under another name (two copies of its state): every import says ``exoffc_app``."""
    pattern = re.compile(r"^\s*(from app(\.| import)|import app\b)|-m app\.", re.M)
    offenders = [
        str(f.relative_to(ROOT))
        for folder in ("exoffc_core", "app", "tests", "benchmarks", "scripts")
        for f in (ROOT / folder).rglob("*")
        if f.is_file() and f.suffix in {".py", ""} and pattern.search(f.read_text(errors="replace"))
    ]
    assert offenders == []


def test_exoffc_app_is_the_app_folder() -> None:
    for name in sorted(folder_packages()):
        if name.startswith("exoffc_app"):
            module = importlib.import_module(name)
            folder = Path(module.__file__).resolve().parent
            assert folder == ROOT / "app" / Path(*name.split(".")[1:]), name
    assert Path(exoffc_app.__file__).resolve() == ROOT / "app" / "__init__.py"
