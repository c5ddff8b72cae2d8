"""Where the shared ADS-B recording is (``SHEPF_REALDATA`` or a ``shared/realdata`` beside a
parent of the repository), and its rows."""
import functools
import gzip
import json
import os
from pathlib import Path

import pytest

NAME = "adsb_raw/afr_cdg_tls_first40min.jsonl.gz"
CDG = (49.0097, 2.5479, 119.0)  # the airport's reference point: a receiver there resolves the taxi


def recording() -> Path:
    roots = [Path(os.environ["SHEPF_REALDATA"])] if "SHEPF_REALDATA" in os.environ else []
    roots += [p / "shared" / "realdata" for p in Path(__file__).resolve().parents]
    for root in roots:
        if (root / NAME).is_file():
            return root / NAME
    pytest.skip(f"the shared recording {NAME} is not here")


@functools.cache
def rows() -> tuple[dict, ...]:
    with gzip.open(recording(), "rt") as f:
        return tuple(json.loads(line) for line in f)
