"""The benchmark's numbers over runs and its printed tables.

Per (regime, sweep point) and method: the pooled RMSE ``sqrt(mean_runs(MSE))`` over the whole
run, after the first 60 s (``settled``) and in the true turns; its ratio to the regime's limit
("limit: filter", or "limit: known mode" in surveillance; for the "... + smoother" rows
"limit: smoother" where the regime has it); the means of NEES, NIS, wrong-mode time, transition
delays, the share of runs whose switch at each guard is within 1 s of the truth, ESS and step
time; divergent runs. The ordering check compares paired
per-run 3-D position RMSEs (mean difference and its standard error over the runs).
"""
from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

# Paper Table 3 (RMSE of 50 simulations): n, e, d [m], psi [deg].
PAPER_TABLE3 = {
    "SR-UKF": (43.586, 29.594, 63.860, 4.862),
    "ASR-UPF-100": (20.658, 21.395, 25.674, 4.206),
    "ASR-UPF-300": (14.377, 12.593, 20.805, 3.551),
    "ASR-UPF-500": (14.476, 12.203, 19.231, 3.704),
}
GUARDS = ("WPT1", "WPT2", "level-off")
SMOOTHER_SUFFIX = " + smoother"
SWITCH_TOLERANCE_S = 1.0
ORDER = (("ASR-UPF-300", "ASR-UKF"), ("ASR-UKF", "SR-UKF"))


def limit_label(regime: str) -> str:
    return "limit: known mode" if regime == "surveillance" else "limit: filter"


def _nanmean(values) -> float:
    a = np.asarray([v for v in values if v is not None], float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan


def _pooled(ok: list[dict], key: str) -> list[float]:
    m = np.array([s[key] for s in ok], float)  # (R, 4)
    return np.sqrt(np.nanmean(m, axis=0)).tolist() if m.size else [math.nan] * 4


def aggregate(runs: list[dict]) -> dict:
    """Per-label aggregate over the runs of one group (same regime and sweep point)."""
    labels = list(dict.fromkeys(lbl for r in runs for lbl in r["scores"]))
    agg = {}
    for label in labels:
        scored = [r["scores"][label] for r in runs if label in r["scores"]]
        ok = [s for s in scored if "failed" not in s]
        a = {"runs": len(ok), "failed": len(scored) - len(ok)}
        if ok:
            delays = np.array([s["delays_s"] for s in ok], float)  # (R, 3)
            a.update(
                rmse=_pooled(ok, "mse"), rmse_settled=_pooled(ok, "mse_settled"),
                rmse_turns=_pooled(ok, "mse_turns"),
                run_pos_rmse=[float(np.sqrt(sum(s["mse"][:3]))) for s in ok],
                nees=_nanmean(s["nees"] for s in ok), nis=_nanmean(s["nis"] for s in ok),
                divergent=int(sum(bool(s["divergent"]) for s in ok)),
                max_error_m=max(s["max_error_m"] for s in ok),
                mode_wrong_fraction=_nanmean(s["mode_wrong_fraction"] for s in ok),
                mode_episodes=_nanmean(s["mode_episodes"] for s in ok),
                delay_per_switch_s=[_nanmean(delays[:, j]) for j in range(delays.shape[1])],
                within_1s_per_switch=[float(np.mean(np.abs(np.nan_to_num(delays[:, j], nan=np.inf))
                                                    <= SWITCH_TOLERANCE_S)) for j in range(delays.shape[1])],
                missed_switches=int(np.isnan(delays).sum()),
                ess_mean=_nanmean(s.get("ess_mean") for s in ok),
                ess_min=min((s["ess_min"] for s in ok if "ess_min" in s), default=math.nan),
                particles_mean=_nanmean(s.get("particles_mean") for s in ok),
                ms_per_step=_nanmean(s["ms_per_step"] for s in ok),
                restarts=_nanmean(s["restarts"] for s in ok),
                convergence_s=_nanmean(s["convergence_s"] for s in ok))
        agg[label] = a
    return agg


def _fmt(v, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}f}"


def _ratio(a: dict, ref: dict, key: str) -> list[float]:
    if not (a.get("runs") and ref.get("runs")):
        return [math.nan] * 3
    return (np.array(a[key][:3]) / np.array(ref[key][:3])).tolist()


def _reference(agg: dict, regime: str, label: str) -> dict:
    """The limit a row is compared with: "limit: smoother" for a smoothed row when present."""
    if label.endswith(SMOOTHER_SUFFIX) and agg.get("limit: smoother", {}).get("runs"):
        return agg["limit: smoother"]
    return agg.get(limit_label(regime), {})


def accuracy_table(agg: dict, regime: str) -> str:
    head = ("| method | n | e | d (m) | psi (deg) | n, e, d / limit | after 60 s: n, e, d / limit "
            "| NEES | NIS | diverged | wrong mode % | ms/step | failed |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for label, a in agg.items():
        if not a.get("runs"):
            lines.append(f"| {label} | " + " | ".join(["-"] * 11) + f" | {a['failed']} |")
            continue
        ref = _reference(agg, regime, label)
        r, rs = _ratio(a, ref, "rmse"), _ratio(a, ref, "rmse_settled")
        lines.append(
            f"| {label} | " + " | ".join(_fmt(v) for v in a["rmse"][:3]) + f" | {_fmt(a['rmse'][3], 3)}"
            + " | " + " / ".join(_fmt(v) for v in r) + " | " + " / ".join(_fmt(v) for v in rs)
            + f" | {_fmt(a['nees'])} | {_fmt(a['nis'])} | {a['divergent']}/{a['runs']}"
            + f" | {_fmt(100 * a['mode_wrong_fraction'], 1)} | {_fmt(a['ms_per_step'])} | {a['failed']} |")
    return "\n".join(lines)


def modes_table(agg: dict) -> str:
    head = ("| method | delay " + " | delay ".join(GUARDS) + " (s) | within 1 s: " + " / ".join(GUARDS)
            + " (% of runs) | missed | wrong-mode episodes | ESS mean | ESS min | particles (mean) |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for label, a in agg.items():
        if not a.get("runs") or not math.isfinite(a["mode_wrong_fraction"]):
            continue
        within = " / ".join(_fmt(100 * v, 0) for v in a.get("within_1s_per_switch", []))
        lines.append(f"| {label} | " + " | ".join(_fmt(v) for v in a["delay_per_switch_s"]) + f" | {within}"
                     + f" | {a['missed_switches']} | {_fmt(a['mode_episodes'])} | {_fmt(a['ess_mean'], 1)}"
                     + f" | {_fmt(a['ess_min'], 1)} | {_fmt(a['particles_mean'], 1)} |")
    return "\n".join(lines)


def turns_table(agg: dict) -> str:
    """Surveillance: horizontal RMSE in the true turns (after 60 s), against the best single mode."""
    def horiz(a):
        return math.hypot(a["rmse_turns"][0], a["rmse_turns"][1]) if a.get("runs") else math.nan
    singles = {k: horiz(a) for k, a in agg.items() if k.startswith("single:")}
    best = min(singles, key=lambda k: singles[k]) if singles else None
    lines = ["| method | horizontal RMSE in turns (m) | vs the best single mode |", "|---|---|---|"]
    for label, a in agg.items():
        h = horiz(a)
        gain = 1 - h / singles[best] if best and math.isfinite(h) else math.nan
        lines.append(f"| {label} | {_fmt(h)} | {_fmt(100 * gain, 0)} % better |")
    if best:
        lines.append(f"\nbest single-mode filter in the turns: {best}")
    return "\n".join(lines)


def order_table(agg_by_group: dict) -> str:
    """Paired comparison of 3-D position RMSE per run: ``a <= b`` within two standard errors."""
    lines = ["| regime | a vs b | mean RMSE difference a - b (m) | standard error | a <= b within 2 SE |",
             "|---|---|---|---|---|"]
    for (regime, point), agg in agg_by_group.items():
        if point is not None:
            continue
        for a_lbl, b_lbl in ORDER:
            a, b = agg.get(a_lbl, {}), agg.get(b_lbl, {})
            if not (a.get("runs") and b.get("runs")) or len(a["run_pos_rmse"]) != len(b["run_pos_rmse"]):
                continue
            d = np.array(a["run_pos_rmse"]) - np.array(b["run_pos_rmse"])
            se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else math.nan
            ok = bool(d.mean() <= 2 * se) if math.isfinite(se) else bool(d.mean() <= 0)
            lines.append(f"| {regime} | {a_lbl} vs {b_lbl} | {d.mean():.3f} | {_fmt(se, 3)} | "
                         f"{'yes' if ok else 'NO'} |")
    return "\n".join(lines)


def sweep_table(agg_by_group: dict) -> str:
    lines = ["| point | method | after 60 s: n / limit | e / limit | d / limit | diverged |",
             "|---|---|---|---|---|---|"]
    for (_regime, point), agg in agg_by_group.items():
        if point is None:
            continue
        ref = agg.get("limit: filter", {})
        for label, a in agg.items():
            if label.startswith("limit") or not a.get("runs"):
                continue
            r = _ratio(a, ref, "rmse_settled")
            lines.append(f"| {point} | {label} | " + " | ".join(_fmt(v) for v in r)
                         + f" | {a['divergent']}/{a['runs']} |")
    return "\n".join(lines)


def paper_table(agg_by_group: dict) -> str:
    """The paper's Table 3 and the ratio ASR-UPF-300 / SR-UKF, the paper's beside ours."""
    ref = np.array(PAPER_TABLE3["ASR-UPF-300"]) / np.array(PAPER_TABLE3["SR-UKF"])
    lines = ["| ratio ASR-UPF-300 / SR-UKF | n | e | d | psi |", "|---|---|---|---|---|",
             "| paper Table 3 | " + " | ".join(f"{v:.3f}" for v in ref) + " |"]
    for (regime, point), agg in agg_by_group.items():
        upf, ukf = agg.get("ASR-UPF-300", {}), agg.get("SR-UKF", {})
        if point is None and upf.get("runs") and ukf.get("runs"):
            ratio = np.array(upf["rmse"]) / np.array(ukf["rmse"])
            lines.append(f"| this benchmark, {regime} | " + " | ".join(f"{v:.3f}" for v in ratio) + " |")
    return "\n".join(lines)


def report(title: str, results: list[dict]) -> tuple[str, dict]:
    """The printed report and the aggregates, keyed ``"regime"`` or ``"regime / point"``."""
    groups: dict = defaultdict(list)
    for r in results:
        point = r.get("point")
        groups[(r["regime"], None if isinstance(point, float) and math.isnan(point) else point)].append(r)
    order = {"matched": 0, "misspecified": 1, "surveillance": 2}
    keys = sorted(groups, key=lambda k: (k[1] is not None, order.get(k[0], 9), str(k[1])))
    agg_by_group = {k: aggregate(groups[k]) for k in keys}
    text = [title]
    for (regime, point), agg in agg_by_group.items():
        if point is not None:
            continue
        n = len(groups[(regime, point)])
        note = (["", f"(rows '...{SMOOTHER_SUFFIX}': ratios to limit: smoother)"]
                if "limit: smoother" in agg and any(k.endswith(SMOOTHER_SUFFIX) for k in agg) else [])
        text += ["", f"## {regime} ({n} runs)", "", accuracy_table(agg, regime), *note, "",
                 "Mode transitions and particles:", "", modes_table(agg)]
        if regime == "surveillance":
            text += ["", "In the turns:", "", turns_table(agg)]
    text += ["", "## ordering (paired per-run 3-D position RMSE)", "", order_table(agg_by_group)]
    if any(p is not None for _, p in keys):
        text += ["", "## sweep: misspecified regime, the paper's Q0 / R0 scaled", "",
                 sweep_table(agg_by_group)]
    text += ["", "## paper Table 3 ratio (compare ratios, not metres)", "", paper_table(agg_by_group)]
    aggs = {(g if p is None else f"{g} / {p}"): a for (g, p), a in agg_by_group.items()}
    return "\n".join(text), aggs
