"""How every compiled function of the project is compiled (numba): one set of options.

- ``cache=True``: compiled once per machine, kept beside the source (``__pycache__``; ``NUMBA_CACHE_DIR``
  elsewhere). numba's cache checks only the file of the function it compiles, but a kernel inlines
  the compiled functions of other files it calls (the law calls the path's spline and the leg's
  regressor): after an edit of one of them the cache would keep the old code. So every cached
  function of the project is stamped with the source of all of them (``COMPILED_SOURCES``): an
  edit of any recompiles them all.
- ``fastmath=False``: IEEE arithmetic, no reassociation: results do not depend on the compiler's choices.
- ``error_model="numpy"``: a division by zero gives inf or NaN, as numpy does, instead of raising.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numba

PACKAGE = Path(__file__).resolve().parent
COMPILED_SOURCES: tuple[Path, ...] = (
    PACKAGE / "jit.py",
    *sorted(p for p in PACKAGE.rglob("*_kernel*.py")),
    PACKAGE / "batch" / "kernels.py",
    PACKAGE / "runtime" / "telemetry.py",
)
"""The files holding the project's compiled code: this one, every ``*_kernel*.py`` and the batch kernels, and the
telemetry row's layout, which the loop's compiled tick writes."""


def source_stamp(files: tuple[Path, ...] = COMPILED_SOURCES) -> str:
    """SHA-256 of the files' names and contents: what every cached function of the project is checked against."""
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


STAMP = source_stamp()


def njit(fn=None, *, parallel: bool = False, cache: bool = True):
    """``numba.njit`` with the project's options (``@njit`` or ``njit(fn, parallel=True)``)."""
    compile_ = numba.njit(cache=cache, fastmath=False, error_model="numpy", parallel=parallel)
    if fn is None:
        return lambda f: _stamped(compile_(f), cache)
    return _stamped(compile_(fn), cache)


def _stamped(dispatcher, cache: bool):
    # numba keeps the stamp its cache index is checked against here (numba ≥ 0.57; the test suite checks it).
    if cache:
        index = dispatcher._cache._cache_file
        index._source_stamp = (index._source_stamp, STAMP)
    return dispatcher


def entry_point(dispatcher, args: tuple):
    """The compiled entry of ``dispatcher`` for the numba types of ``args`` (compiled or loaded from the cache now).

    Calling it skips numba's per-call dispatch on the arguments' types, which costs more than the work of a
    small kernel with many arguments (a tick's step: about 26 µs through the dispatcher, 7 µs through the
    entry). Only for a caller that passes arguments of exactly these types on every call (it builds them
    itself): the entry unboxes them as these types without checking.
    """
    return dispatcher.compile(signature_of(args))


def signature_of(args: tuple) -> tuple:
    """The numba types of ``args`` (what ``entry_point`` compiled for; a test compares the two)."""
    return tuple(numba.typeof(a) for a in args)
