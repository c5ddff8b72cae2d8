"""Cost of one step's mode transitions (guard features + guard matrix) of the hybrid filters.

    python benchmarks/guard_step.py            # a markdown table: model x filters, median ms

The inputs are what a particle step hands the transitions: B filters (one per mode history)
spread over every mode, states around the guards' thresholds, a random positive-definite
covariance per filter. One BLAS thread; compare two commits in one run (worktrees, PYTHONPATH),
the machine is shared.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from shepf_ros.core.dynamics import input_map  # noqa: E402
from shepf_ros.core.geodesy import Datum  # noqa: E402
from shepf_ros.core.model_file import load_model  # noqa: E402
from shepf_ros.core.observation import Observer  # noqa: E402
from shepf_ros.core.transitions import guard_features, guard_matrix  # noqa: E402


def median_ms(model_name: str, filters: int, calls: int = 200) -> float:
    model = load_model(model_name)
    datum = model.datum or Datum(47.0, 8.0, 500.0)
    observer = Observer(datum, model.projection, model.layout)
    rng = np.random.default_rng(0)
    n = model.layout.dim
    x = rng.normal(0.0, 1.0, (filters, n)) * np.r_[3000.0, 3000.0, 500.0, 1.0, np.full(n - 4, 0.05)]
    Q = rng.normal(0.0, 0.1, (filters, n, n))
    P = Q @ np.swapaxes(Q, -1, -2)  # (B, n, n)
    u = np.array([60.0, 20.0, 1.2, 0.0, 0.0, 0.0])
    A = np.broadcast_to(input_map(model.projection, datum.lat_deg, datum.lon_deg, datum.h_m, datum),
                        (filters, 3, 3))
    src = rng.integers(0, len(model.modes), filters)
    read = getattr(model, "guard_features_read", None)
    extra = () if read is None else (read,)  # before 51e62df: every feature

    def once():
        f, Cf = guard_features(x, P, u, A, observer, *extra)
        return guard_matrix(model, src, f, Cf, model.dt_nominal)

    once()
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        once()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> None:
    print("| model | filters | guard features + matrix [ms, median] |")
    print("|---|---|---|")
    for model_name in ("aircraft", "base_turn"):
        for filters in (30, 300):
            print(f"| {model_name} | {filters} | {median_ms(model_name, filters):.2f} |")


if __name__ == "__main__":
    main()
