"""How every compiled function of the project is compiled (numba): one set of options.

- ``cache=True``: compiled once per machine, kept beside the source (``__pycache__``; ``NUMBA_CACHE_DIR``
  elsewhere). numba's cache sees only the file of the function it compiles: a kernel that calls a
  compiled function of another file keeps the old callee's code after an edit of it, so such kernels
  are checked against their callee on first use (``batch.kernels.check_cache``).
- ``fastmath=False``: IEEE arithmetic, no reassociation: results do not depend on the compiler's choices.
- ``error_model="numpy"``: a division by zero gives inf or NaN, as numpy does, instead of raising.
"""

from __future__ import annotations

import numba


def njit(fn=None, *, parallel: bool = False, cache: bool = True):
    """``numba.njit`` with the project's options (``@njit`` or ``njit(fn, parallel=True)``)."""
    compile_ = numba.njit(cache=cache, fastmath=False, error_model="numpy", parallel=parallel)
    return compile_ if fn is None else compile_(fn)
