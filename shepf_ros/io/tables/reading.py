"""Reading a trajectory table file (``.parquet``, ``.csv``, ``.jsonl``) into the convention of
:mod:`~shepf_ros.io.tables.columns`."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from shepf_ros.io.tables.columns import TableError, normalise

SUFFIXES = (".parquet", ".csv", ".jsonl")


def is_table_path(path: Path) -> bool:
    """True for a file name this package reads as a table (by its suffix)."""
    return path.suffix.lower() in SUFFIXES


def read_table(path: Path, renames: dict[str, str] | None = None) -> pd.DataFrame:
    """The table at ``path``, normalised (:func:`~shepf_ros.io.tables.columns.normalise`).
    Raises :class:`TableError` (one line) for a missing or unreadable file or a bad column."""
    if not path.is_file():
        raise TableError(f"no such file: {path}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".parquet":
            raw = pd.read_parquet(path)
        elif suffix == ".csv":
            raw = pd.read_csv(path)
        elif suffix == ".jsonl":
            raw = pd.read_json(path, lines=True)
        else:
            raise TableError(f"{path}: not a table ({', '.join(SUFFIXES)})")
    except TableError:
        raise
    except Exception as exc:  # each reader has its own errors (ArrowInvalid, ParserError, ...)
        why = " ".join(str(exc).split())[:200]
        raise TableError(f"cannot read {path} as {suffix[1:]}: {type(exc).__name__}: {why}") from None
    if raw.empty:
        raise TableError(f"{path}: the table has no rows")
    return normalise(raw, renames)
