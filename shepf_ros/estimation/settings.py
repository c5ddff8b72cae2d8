"""The settings schema: one record per setting, declared once as a field of a settings dataclass.

A settings dataclass (a subclass of :class:`Settings`, each field made with :func:`setting`)
declares, per field, the type (the default's), unit, range or choices, description and default.
That one record (:class:`Setting`) feeds

* the dataclass itself: construction coerces (an integer given for a real becomes a float, a
  datum sequence a list of floats); :meth:`Settings.validate` only checks, it never changes a
  value;
* the ROS parameter descriptors of the nodes (``shepf_ros/ros/parameters.py``: description,
  ``FloatingPointRange`` / ``IntegerRange``, ``read_only`` unless a change at run time is
  supported);
* the command-line options that expose the same settings (:meth:`Setting.cli_type`,
  :meth:`Setting.help`).

The settings themselves are declared in ``estimation/params.py``. No ROS import here.
"""
from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from functools import cache
from typing import Any

import yaml

KINDS = (bool, int, float, str, list)  # list = a list of reals


@dataclass(frozen=True)
class Setting:
    """One setting: name, default (whose type is the setting's), description, unit, limits.

    ``low`` / ``high`` bound numbers (``open_low`` / ``open_high`` exclude the bound);
    ``choices`` lists the allowed strings; ``non_empty`` refuses a blank string; ``extra`` is a
    further check (value -> problem text or None); ``read_only``: no change at run time.
    """

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    choices: tuple[str, ...] = ()
    non_empty: bool = False
    read_only: bool = True
    extra: Callable[[Any], str | None] | None = None
    constraints: str = ""  # what ``extra`` checks, in words (ROS additional_constraints)

    @property
    def kind(self) -> type:
        """bool, int, float, str or list (a list of reals)."""
        return type(self.default)

    # ------------------------------------------------------------------ values
    def coerce(self, value: Any) -> Any:
        """The value in this setting's type when that is lossless (int -> float for a real,
        a sequence of reals -> list of floats, None -> [] for a list); else unchanged."""
        if self.kind is float and _is_int(value):
            return float(value)
        if self.kind is list:
            if value is None:
                return []
            if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
                items = value.tolist() if hasattr(value, "tolist") else list(value)
                if all(_is_int(v) or isinstance(v, float) for v in items):
                    return [float(v) for v in items]
        return value

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not valid for this setting (a sentence naming it), or None."""
        name = f"parameter '{self.name}'"
        kind = self.kind
        if kind is bool and not isinstance(value, bool):
            return f"{name} must be true or false, got {value!r}"
        if kind is int and not _is_int(value):
            return f"{name} must be an integer, got {value!r}"
        if kind is float and not _is_real(value):
            return f"{name} must be a finite number, got {value!r}"
        if kind is str and not isinstance(value, str):
            return f"{name} must be a string, got {value!r}"
        if kind is list and not (isinstance(value, (list, tuple)) and all(_is_real(v) for v in value)):
            return f"{name} must be a list of finite numbers, got {value!r}"
        if kind in (int, float) and not self._in_range(value):
            shown = f"{value:g}" if kind is float else str(value)
            return f"{name} must be in {self.range_text()}, got {shown}"
        if self.choices and value not in self.choices:
            return f"{name} must be one of {', '.join(repr(c) if not c else c for c in self.choices)}; " \
                   f"got {value!r}"
        if self.non_empty and not value.strip():
            return f"{name} must not be empty"
        if self.extra is not None:
            return self.extra(value)
        return None

    def check(self, value: Any) -> None:
        """Raise ``ValueError`` (one sentence naming the setting) unless ``value`` is valid."""
        problem = self.problem(value)
        if problem is not None:
            raise ValueError(problem)

    def _in_range(self, value) -> bool:
        if self.low is not None and (value <= self.low if self.open_low else value < self.low):
            return False
        return not (self.high is not None and (value >= self.high if self.open_high else value > self.high))

    # ------------------------------------------------------------------- texts
    def range_text(self) -> str:
        """``[2, 100000]``, ``(0, 1000]`` ... ("" without bounds)."""
        if self.low is None and self.high is None:
            return ""
        lo = "-inf" if self.low is None else _number(self.low, self.kind)
        hi = "inf" if self.high is None else _number(self.high, self.kind)
        return f"{'(' if self.open_low else '['}{lo}, {hi}{')' if self.open_high else ']'}"

    def constraints_text(self) -> str:
        """What is allowed, in words: range, choices and the further rule."""
        parts = []
        if self.range_text():
            parts.append(f"in {self.range_text()}")
        if self.choices:
            parts.append("one of " + ", ".join(c or '""' for c in self.choices))
        if self.non_empty:
            parts.append("not empty")
        if self.constraints:
            parts.append(self.constraints)
        return "; ".join(parts)

    def describe(self) -> str:
        """The description with the unit: the ROS parameter description."""
        return f"{self.description} [{self.unit}]" if self.unit else self.description

    def help(self) -> str:
        """Command-line help: description, unit, what is allowed, default."""
        allowed = self.constraints_text()
        default = yaml.safe_dump(self.default, default_flow_style=True).strip().removesuffix("...").strip()
        return f"{self.describe()}; {allowed + '; ' if allowed else ''}default {default}"

    def cli_type(self) -> Callable[[str], Any]:
        """An argparse ``type=``: text -> checked value (``ArgumentTypeError`` with the problem)."""
        def parse(text: str):
            try:
                value = self.coerce(yaml.safe_load(text)) if self.kind is not str else text
            except yaml.YAMLError:
                value = text
            problem = self.problem(value)
            if problem is not None:
                raise argparse.ArgumentTypeError(problem.replace(f"parameter '{self.name}' ", ""))
            return value
        parse.__name__ = self.name
        return parse


def _number(value: float, kind: type) -> str:
    return str(int(value)) if kind is int else f"{value:g}"


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_real(value) -> bool:
    """A finite int or float (not a bool)."""
    return _is_int(value) or (isinstance(value, float) and math.isfinite(value))


def setting(default, description: str, **spec):
    """A dataclass field declaring a :class:`Setting` (its name is the field's)."""
    meta = {"setting": (default, description, spec)}
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=meta)
    return field(default=default, metadata=meta)


@cache
def settings_of(cls) -> dict[str, Setting]:
    """The :class:`Setting` of every field of a settings dataclass, in declaration order."""
    out = {}
    for f in fields(cls):
        default, description, spec = f.metadata["setting"]
        assert type(default) in KINDS, f.name
        out[f.name] = Setting(f.name, default, description, **spec)
    return out


class Settings:
    """Base of a settings dataclass: coercion at construction, non-mutating validation."""

    def __post_init__(self) -> None:
        for s in settings_of(type(self)).values():
            setattr(self, s.name, s.coerce(getattr(self, s.name)))

    @classmethod
    def settings(cls) -> dict[str, Setting]:
        return settings_of(cls)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first bad setting; changes nothing."""
        for s in settings_of(type(self)).values():
            s.check(getattr(self, s.name))

    @classmethod
    def from_dict(cls, values: dict, ignore: tuple[str, ...] = ()):
        """Build from ``{name: value}``; unknown names (except ``ignore``) raise ``ValueError``.
        Validated."""
        known = settings_of(cls)
        for name in values:
            if name not in known and name not in ignore:
                raise ValueError(f"unknown parameter '{name}'")
        params = cls(**{k: v for k, v in values.items() if k in known})
        params.validate()
        return params

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def description(cls, name: str) -> str:
        return settings_of(cls)[name].describe()
