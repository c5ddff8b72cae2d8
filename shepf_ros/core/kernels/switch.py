"""The switch between the compiled kernels (numba) and the numpy reference.

The environment variable ``SHEPF_KERNELS=numpy`` (or :func:`set_backend` / :func:`using`) runs
the numpy reference everywhere; the default is ``numba``, and a missing numba falls back to
numpy with a warning.
"""
from __future__ import annotations

import os
import warnings
from contextlib import contextmanager

_requested = os.environ.get("SHEPF_KERNELS", "numba").strip().lower() or "numba"
if _requested not in ("numba", "numpy"):
    warnings.warn(f"SHEPF_KERNELS={_requested!r} is neither 'numba' nor 'numpy': using numba", stacklevel=1)
    _requested = "numba"

try:
    if _requested != "numba":
        raise ImportError
    import numba  # noqa: F401  (only whether it imports: the kernel modules use it)

    HAVE_NUMBA = True
except ImportError:  # numpy reference only
    HAVE_NUMBA = False
    if _requested == "numba":
        warnings.warn("numba is not installed: the core runs its numpy reference (slower)", stacklevel=1)

_backend = "numba" if HAVE_NUMBA else "numpy"


def enabled() -> bool:
    """Whether the compiled kernels are in use (else the numpy reference)."""
    return _backend == "numba"


def backend() -> str:
    return _backend


def set_backend(name: str) -> None:
    """``"numba"`` (compiled kernels) or ``"numpy"`` (the reference); numba needs to be installed."""
    global _backend
    if name not in ("numba", "numpy"):
        raise ValueError(f"kernel backend must be 'numba' or 'numpy', got {name!r}")
    if name == "numba" and not HAVE_NUMBA:
        raise RuntimeError("numba kernels unavailable (not installed, or SHEPF_KERNELS=numpy at import)")
    _backend = name


@contextmanager
def using(name: str):
    """Context manager: run with backend ``name``, then restore the previous one."""
    old = _backend
    set_backend(name)
    try:
        yield
    finally:
        set_backend(old)
