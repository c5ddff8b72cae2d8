"""The typed field readers of the model-file loader (:mod:`.model_file`): each takes one value
of the parsed YAML document and returns it checked, or raises :class:`ModelFileError` naming
the field.
"""
from __future__ import annotations

import numpy as np


class ModelFileError(ValueError):
    """A model file that cannot be used; the message names the offending field."""


def mapping(value, field: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ModelFileError(f"{field}: must be a mapping")
    return value


def boolean(value, field: str) -> bool:
    if not isinstance(value, bool):
        raise ModelFileError(f"{field}: must be true or false, got {value!r}")
    return value


def no_unknown(d: dict, allowed: set, where: str) -> None:
    extra = set(d) - allowed
    if extra:
        raise ModelFileError(f"{where}: unknown field(s) {sorted(extra)} (allowed: {sorted(allowed)})")


def number(value, field: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelFileError(f"{field}: must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise ModelFileError(f"{field}: must be finite, got {value!r}")
    return v


def positive(value, field: str, zero_ok: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelFileError(f"{field}: must be a number, got {value!r}") from None
    if not (np.isfinite(v) and (v > 0 or (zero_ok and v == 0))):
        raise ModelFileError(f"{field}: must be a finite number {'>=' if zero_ok else '>'} 0, got {value!r}")
    return v


def array(value, shape: tuple, field: str) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelFileError(f"{field}: must be numeric, got {value!r}") from None
    if a.shape != shape:
        raise ModelFileError(f"{field}: wrong shape {a.shape}, expected {shape}")
    if not np.isfinite(a).all():
        raise ModelFileError(f"{field}: contains NaN or infinity")
    return a


def variances(value, n: int, field: str, zero_ok: bool = False) -> np.ndarray:
    if value is None:
        raise ModelFileError(f"{field}: missing ({n} variances)")
    a = array(value, (n,), field)
    if (a < 0).any() or (not zero_ok and (a == 0).any()):
        raise ModelFileError(f"{field}: variances must be {'>=' if zero_ok else '>'} 0, got {a.tolist()}")
    return a
