"""The benchmark's numbers over runs and its printed tables: per-method aggregates of one regime
(the pooled RMSE ``sqrt(mean_runs(MSE))`` and the means of the other metrics, NaN-aware), the
result table, and the paper's Table 3 with the ASR-UPF / SR-UKF ratios beside ours."""
from __future__ import annotations

import math

import numpy as np

# Paper Table 3 (RMSE of 50 simulations): n, e, d [m], psi [deg].
PAPER_TABLE3 = {
    "SR-UKF": (43.586, 29.594, 63.860, 4.862),
    "ASR-UPF-100": (20.658, 21.395, 25.674, 4.206),
    "ASR-UPF-300": (14.377, 12.593, 20.805, 3.551),
    "ASR-UPF-500": (14.476, 12.203, 19.231, 3.704),
}


def _nanmean(values) -> float:
    a = np.asarray([v for v in values if v is not None], float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan


def aggregate(runs: list[dict], labels: list[str]) -> dict:
    """Per-method aggregate over the runs of one regime (see :mod:`shepf_ros.sim.benchmark`)."""
    agg = {}
    for label in labels:
        ok = [r["scores"][label] for r in runs if "failed" not in r["scores"][label]]
        failed = len(runs) - len(ok)
        if not ok:
            agg[label] = {"failed": failed, "runs": 0}
            continue
        delays = np.array([s["delays_s"] for s in ok], float)  # (R, 3)
        conv = np.array([s["convergence_s"] for s in ok], float)
        agg[label] = {
            "runs": len(ok),
            "failed": failed,
            "rmse": np.sqrt(np.mean([s["mse"] for s in ok], axis=0)).tolist(),
            "mode_episodes": _nanmean(s["mode_episodes"] for s in ok),
            "mode_wrong_fraction": _nanmean(s["mode_wrong_fraction"] for s in ok),
            "delay_s": _nanmean(delays.ravel()),
            "delay_per_switch_s": [_nanmean(delays[:, j]) for j in range(delays.shape[1])],
            "missed_switches": int(np.isnan(delays).sum()) if label != "raw fix" else None,
            "convergence_s": _nanmean(conv),
            "converged": int(np.isfinite(conv).sum()),
            "ms_per_step": _nanmean(s["ms_per_step"] for s in ok),
            "fallbacks": _nanmean(s["fallbacks"] for s in ok),
        }
    return agg


def _fmt(v, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}f}"


def result_table(agg: dict, labels: list[str], runs: int) -> str:
    """Markdown table: the paper's Table 3 columns plus the extra metrics."""
    head = ("| method | n (m) | e (m) | d (m) | psi (deg) | wrong-mode episodes | wrong-mode time % "
            "| mean delay (s) | missed switches | convergence (s) | converged | ms/step | failed |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for label in labels:
        a = agg[label]
        if not a.get("runs"):
            lines.append(f"| {label} | - | - | - | - | - | - | - | - | - | - | - | {a['failed']}/{runs} |")
            continue
        pct = 100 * a["mode_wrong_fraction"]
        lines.append(
            f"| {label} | " + " | ".join(_fmt(v) for v in a["rmse"])
            + f" | {_fmt(a['mode_episodes'], 2)} | {_fmt(pct, 1)}"
            + f" | {_fmt(a['delay_s'], 2)} | {'-' if a['missed_switches'] is None else a['missed_switches']}"
            + f" | {_fmt(a['convergence_s'], 1)} | {a['converged']}/{a['runs']} | {_fmt(a['ms_per_step'], 2)}"
            + f" | {a['failed']}/{runs} |"
        )
    return "\n".join(lines)


def ratio_label(particles: list[int]) -> str | None:
    """The ASR-UPF column compared with the paper's ASR-UPF-300 (300 if run, else the nearest)."""
    if not particles:
        return None
    return f"ASR-UPF-{min(particles, key=lambda n: abs(n - 300))}"


def paper_table(agg_by_regime: dict, upf_label: str | None) -> str:
    """The paper's Table 3 and the ratio ASR-UPF / SR-UKF, the paper's beside ours."""
    lines = ["| paper Table 3 | n (m) | e (m) | d (m) | psi (deg) |", "|---|---|---|---|---|"]
    for label, row in PAPER_TABLE3.items():
        lines.append(f"| {label} | " + " | ".join(f"{v:.3f}" for v in row) + " |")
    ref = np.array(PAPER_TABLE3["ASR-UPF-300"]) / np.array(PAPER_TABLE3["SR-UKF"])
    lines += ["", f"| ratio {upf_label or 'ASR-UPF'} / SR-UKF | n | e | d | psi |", "|---|---|---|---|---|",
              "| paper (ASR-UPF-300 / SR-UKF) | " + " | ".join(f"{v:.3f}" for v in ref) + " |"]
    for regime, agg in agg_by_regime.items():
        upf, ukf = agg.get(upf_label or "", {}), agg.get("SR-UKF", {})
        if upf.get("runs") and ukf.get("runs"):
            ratio = np.array(upf["rmse"]) / np.array(ukf["rmse"])
            lines.append(f"| this benchmark, {regime} | " + " | ".join(f"{v:.3f}" for v in ratio) + " |")
        else:
            lines.append(f"| this benchmark, {regime} | - | - | - | - |")
    return "\n".join(lines)


def report(title: str, aggs: dict, labels: list[str], runs: dict[str, int], upf_label: str | None) -> str:
    """The printed report: ``title``, a result table per regime (``runs`` per regime), then the
    paper's Table 3 and the ratios."""
    text = [title]
    for regime, agg in aggs.items():
        text += ["", f"## regime: {regime}", "", result_table(agg, labels, runs[regime])]
    text += ["", "## paper Table 3 and ratios (compare ratios, not metres)", "", paper_table(aggs, upf_label)]
    return "\n".join(text)
