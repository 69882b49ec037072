"""numba's on-disk cache of the project's kernels cannot keep stale code (``exoffc_core.jit``).

numba checks a cached function against its own file only, but our kernels inline compiled functions
of other files (the law: the path's spline, the leg's regressor; the batched loop: the law and the
plant). Every cached kernel is therefore stamped with all compiled sources: these tests show that
the stamp covers every such file, that it changes with any of them, and that numba reloads a cached
function under an equal stamp and recompiles it under another (in fresh processes, on a real cache).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

from exoffc_core import jit

ROOT = Path(__file__).resolve().parents[1]


def test_the_stamp_covers_every_file_with_compiled_code() -> None:
    # A module that compiles imports ``njit``; one that only calls compiled code through ``entry_point`` does not.
    compiles = re.compile(r"from exoffc_core\.jit import [^\n]*\bnjit\b")
    users = {p for p in (ROOT / "exoffc_core").rglob("*.py") if compiles.search(p.read_text())}
    assert users, "no module compiles anything?"
    assert users <= set(jit.COMPILED_SOURCES), sorted(str(p) for p in users - set(jit.COMPILED_SOURCES))
    names = {p.name for p in jit.COMPILED_SOURCES}
    assert {"path_kernels.py", "regressor_kernel.py", "law_kernel.py", "plant_kernels.py", "kernels.py"} <= names


def test_the_stamp_changes_with_any_compiled_file(tmp_path) -> None:
    copies = []
    for i, f in enumerate(jit.COMPILED_SOURCES):
        c = tmp_path / f"{i}_{f.name}"
        shutil.copy(f, c)
        copies.append(c)
    files = tuple(copies)
    base = jit.source_stamp(files)
    assert base == jit.source_stamp(files)
    for c in files:
        text = c.read_text()
        c.write_text(text + "\n# edited\n")
        assert jit.source_stamp(files) != base, c.name
        c.write_text(text)
    assert jit.source_stamp(files) == base


def test_the_project_kernels_carry_the_stamp() -> None:
    from exoffc_core.batch import kernels
    from exoffc_core.control import law_kernel
    from exoffc_core.model import path_kernels
    from exoffc_core.sim import plant_kernels

    for f in (law_kernel.leg_law, path_kernels.evaluate, plant_kernels.rk4_period, kernels._kernels["step", True]):
        assert f._cache._cache_file._source_stamp[1] == jit.STAMP


SCRIPT = textwrap.dedent(
    """
    import sys
    from exoffc_core import jit
    jit.STAMP = sys.argv[1]  # what an edit of another compiled file would change
    sys.path.insert(0, sys.argv[2])
    import probe_kernel
    print(probe_kernel.twice(1.5), probe_kernel.twice.stats.cache_hits, probe_kernel.twice.stats.cache_misses)
    """
)


def run_probe(tmp_path: Path, stamp: str) -> str:
    out = subprocess.run([sys.executable, "-c", SCRIPT, stamp, str(tmp_path)], capture_output=True, text=True,
                         check=True, cwd=tmp_path)  # fmt: skip
    return out.stdout.strip()


def test_numba_reloads_under_the_same_stamp_and_recompiles_under_another(tmp_path) -> None:
    (tmp_path / "probe_kernel.py").write_text(
        "from exoffc_core.jit import njit\n\n\n@njit\ndef twice(x):\n    return 2.0 * x\n"
    )
    first = run_probe(tmp_path, "A")
    assert first.startswith("3.0 Counter()") and "(float64,): 1" in first  # compiled: a miss, then saved
    again = run_probe(tmp_path, "A")
    assert again.startswith("3.0 Counter({(float64,): 1})"), again  # loaded from the cache
    other = run_probe(tmp_path, "B")
    assert other.startswith("3.0 Counter()") and "(float64,): 1" in other, other  # stale: recompiled
