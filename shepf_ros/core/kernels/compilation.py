"""How the kernels are compiled: numba, float64, ``cache=True``, at import.

Every kernel has an explicit signature (:func:`signature`), so importing the package compiles
them, or loads them from numba's cache (``__pycache__`` beside each module, else numba's user
cache directory; ~10 s to compile, ~0.3 s to load): an estimator never compiles during a step,
and a call with other types raises ``TypeError`` instead of compiling. Callers pass
C-contiguous float64 arrays (``bank`` does).

A kernel's cache entry holds the helpers it calls compiled into it, but numba checks only the
kernel's own file for changes (a documented limitation: "cache invalidation fails to recognize
changes in functions defined in a different file"). The entries of this package are stamped
with the digest of all its modules as well, and of the core modules whose functions the kernels
compile (``COMPILED_FROM_CORE``), so that a change in any of them recompiles every kernel, as
when they were one file.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numba

_FM = {"contract", "reassoc", "nsz"}  # FMA and reassociation only: NaN / inf semantics kept
COMPILED_FROM_CORE = ("mode_kind.py",)  # core modules whose functions the kernels jit


def _package_digest() -> bytes:
    """sha256 over the name and the contents of every module of this package and of
    ``COMPILED_FROM_CORE``."""
    digest = hashlib.sha256()
    here = Path(__file__).parent
    for path in sorted(here.glob("*.py")) + [here.parent / name for name in COMPILED_FROM_CORE]:
        digest.update(path.name.encode() + hashlib.sha256(path.read_bytes()).digest())
    return digest.digest()


_PACKAGE_DIGEST = _package_digest()


class _PackageStamp:
    """Mixin of a numba cache locator: its source stamp holds the package's digest too."""

    def get_source_stamp(self):
        return _PACKAGE_DIGEST, super().get_source_stamp()


def _stamped(locator: type) -> type[object]:
    """numba's cache locator class ``locator`` with the package's digest in its source stamp."""
    return type(locator.__name__, (_PackageStamp, locator), {})


def _stamped_cache_class():
    """numba's FunctionCache with the package's digest in its locators' source stamps, or None
    if this numba's cache internals (``numba.core.caching``) are not the ones this was written
    against: the kernels then use plain ``cache=True``, whose only loss is the staleness above."""
    try:
        from numba.core import caching

        class _CacheImpl(caching.CompileResultCacheImpl):
            _locator_classes = [_stamped(c) for c in caching.CompileResultCacheImpl._locator_classes]

        class _FunctionCache(caching.FunctionCache):
            _impl_class = _CacheImpl

        return _FunctionCache
    except (ImportError, AttributeError, TypeError):
        return None


_FUNCTION_CACHE = _stamped_cache_class()


def jit(func):
    """A helper of the kernels, compiled for the types it is called with (and cached)."""
    if _FUNCTION_CACHE is None:
        return numba.njit(fastmath=_FM, error_model="numpy", nogil=True, cache=True)(func)
    dispatcher = numba.njit(fastmath=_FM, error_model="numpy", nogil=True)(func)
    dispatcher._cache = _FUNCTION_CACHE(func)  # Dispatcher.enable_caching, with the package's stamp
    return dispatcher


def signature(sig: str):
    """Eager compilation (or a cache load) of a kernel with this exact signature."""

    def compiled(func):
        dispatcher = jit(func)
        dispatcher.compile(sig)
        dispatcher.disable_compile()
        return dispatcher

    return compiled
