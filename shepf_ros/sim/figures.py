"""PNG figures of one benchmark run, laid out like the paper's Figs. 4-7 (matplotlib, Agg).

``example`` is the dict the benchmark keeps for its first run of a regime:
``t_true`` (K,), ``mode_true`` (K,), ``ne_true`` (K, 2), ``switch_times`` (3,), ``mode_names``,
and ``methods``: label -> {``t`` (T,), ``err`` (T, 4) [m, m, m, rad], ``x`` (T, 4),
``map_mode`` (T,) or None, ``alpha`` (T, M) or None}.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (backend first)
import numpy as np  # noqa: E402

STATE_LABELS = ("north error [m]", "east error [m]", "down error [m]", "azimuth error [deg]")


def _switch_lines(ax, switch_times) -> None:
    for ts in switch_times:
        ax.axvline(ts, color="0.6", lw=0.8, ls=":")


def errors_figure(example: dict, path: Path) -> None:
    """Fig. 4: position and azimuth error vs time, one line per method."""
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    for label, m in example["methods"].items():
        err = m["err"].copy()
        err[:, 3] = np.degrees(err[:, 3])
        for i, ax in enumerate(axes):
            ax.plot(m["t"], err[:, i], lw=0.8, label=label)
    for i, ax in enumerate(axes):
        ax.set_ylabel(STATE_LABELS[i])
        _switch_lines(ax, example["switch_times"])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Estimation error of position and azimuth (dotted: true mode switches)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def modes_figure(example: dict, labels: list[str], path: Path) -> None:
    """Fig. 5: true mode and the MAP mode of the given methods over time."""
    names = example["mode_names"]
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.step(example["t_true"], example["mode_true"], where="post", color="k", lw=2, label="true")
    for k, label in enumerate(labels):
        m = example["methods"][label]
        offset = 0.08 * (k + 1)
        ax.step(m["t"], np.asarray(m["map_mode"]) + offset, where="post", lw=1, label=f"{label} (MAP)")
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("time [s]")
    ax.set_title("True vs estimated (MAP) mode; estimates offset vertically for visibility")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def probabilities_figure(example: dict, label: str, path: Path) -> None:
    """Figs. 6 / 7: mode probabilities of one method over time."""
    m = example["methods"][label]
    fig, ax = plt.subplots(figsize=(9, 4))
    for j, name in enumerate(example["mode_names"]):
        ax.plot(m["t"], m["alpha"][:, j], lw=1, label=name)
    _switch_lines(ax, example["switch_times"])
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("probability")
    ax.set_title(f"Mode probabilities, {label}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def track_figure(example: dict, path: Path) -> None:
    """Plan view: true track and the estimated tracks (east right, north up) [km]."""
    fig, ax = plt.subplots(figsize=(7, 6))
    ne = example["ne_true"] / 1000.0
    ax.plot(ne[:, 1], ne[:, 0], color="k", lw=2, label="truth")
    for label, m in example["methods"].items():
        style = {"ls": "none", "marker": ".", "ms": 2} if m["map_mode"] is None else {"lw": 0.8}
        ax.plot(m["x"][:, 1] / 1000.0, m["x"][:, 0] / 1000.0, label=label, **style)
    ax.plot([0], [0], "k^", ms=8, label="IAF / datum")
    ax.set_xlabel("east [km]")
    ax.set_ylabel("north [km]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Plan view of the base turn")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(example: dict, out_dir: Path, prefix: str, upf_label: str | None) -> list[Path]:
    """Write all figures of ``example`` to ``out_dir`` as ``{prefix}_*.png``; returns the paths."""
    out_dir = Path(out_dir)
    paths = {
        "errors": out_dir / f"{prefix}_fig4_errors.png",
        "modes": out_dir / f"{prefix}_fig5_modes.png",
        "track": out_dir / f"{prefix}_track.png",
    }
    errors_figure(example, paths["errors"])
    mode_labels = [lbl for lbl in ("SR-UKF", upf_label) if lbl in example["methods"]]
    modes_figure(example, mode_labels, paths["modes"])
    track_figure(example, paths["track"])
    if upf_label in example["methods"]:
        paths["upf_prob"] = out_dir / f"{prefix}_fig6_probabilities_{upf_label}.png"
        probabilities_figure(example, upf_label, paths["upf_prob"])
    if "SR-UKF" in example["methods"]:
        paths["ukf_prob"] = out_dir / f"{prefix}_fig7_probabilities_SR-UKF.png"
        probabilities_figure(example, "SR-UKF", paths["ukf_prob"])
    return list(paths.values())
