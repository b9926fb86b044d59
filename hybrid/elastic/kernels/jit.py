"""The one place numba is set up: :func:`jit` compiles a kernel with the
project's options (cached on disk, no GIL, numpy's error model; no
fastmath, no threads: every kernel is deterministic), or gives None where
numba is not installed.

numba's cache does not see a change to a callee: edit a caller too, or clear
the ``__pycache__`` beside the kernels, when changing a helper.
"""

from __future__ import annotations

try:  # pragma: no cover - exercised by whichever is installed
    import numba
except ImportError:  # pragma: no cover
    numba = None

#: the options every kernel is compiled with
OPTIONS = dict(cache=True, nogil=True, error_model="numpy")


def available() -> bool:
    """Whether the numba backend can be used here."""
    return numba is not None


def jit(fn, inline: bool = False):
    """``fn`` compiled (``inline``: into its callers' loops, for the small
    per-cell helpers), or None without numba."""
    if numba is None:  # pragma: no cover
        return None
    return numba.njit(**({"inline": "always"} if inline else {}), **OPTIONS)(fn)
