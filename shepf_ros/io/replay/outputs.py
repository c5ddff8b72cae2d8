"""Replay outputs: the output bag's estimate messages, ``estimates.csv``, ``track.png``, the printed
summary, and the comparison of the estimates with the recorded truth and with the fixes."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from shepf_ros.core import geodesy
from shepf_ros.core.frames import wrap_2pi
from shepf_ros.estimation.buffer import FIX_VELOCITY_AFTER_S
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.io import messages
from shepf_ros.io.bag import jazzy_typestore
from shepf_ros.io.replay.decimated import Decimated
from shepf_ros.io.replay.metrics import mode_agreement

OUT_POSE, OUT_PROBS = "/shepf/pose", "/shepf/mode_probabilities"
OUT_MODE, OUT_ODOM = "/shepf/mode", "/shepf/odometry"
OUT_SMOOTHED_POSE, OUT_SMOOTHED_PROBS = "/shepf/smoothed_pose", "/shepf/smoothed_mode_probabilities"
ESTIMATE_TOPICS = (OUT_POSE, OUT_PROBS, OUT_MODE, OUT_ODOM)  # every replay writes these
SMOOTHED_TOPICS = (OUT_SMOOTHED_POSE, OUT_SMOOTHED_PROBS)  # --smooth also these
OUTPUT_TOPICS = ESTIMATE_TOPICS + SMOOTHED_TOPICS  # what a replay of a replay does not copy


class OutputMessages:
    """Estimate -> the node's output messages (rosbags typestore objects) with their topics."""

    TOPICS = {"pose": OUT_POSE, "mode_probabilities": OUT_PROBS, "mode": OUT_MODE, "odometry": OUT_ODOM}

    def __init__(self, params: EstimatorParams):
        self.types = messages.MessageTypes.rosbags(jazzy_typestore())
        self.params = params

    def build(self, est) -> list[tuple[str, object]]:
        p = self.params
        msgs = messages.estimate_to_msgs(est, self.types, p.frame_id, p.child_frame_id, p.velocity_sigma_mps)
        return [(self.TOPICS[role], msg) for role, msg in msgs.items()]


class EstimateLog:
    """estimates.csv rows, written as they come, the count, and for the plot a decimated
    buffer (:class:`~shepf_ros.io.replay.decimated.Decimated`: t, n, e, d, the mode
    probabilities), bounded whatever the length. Beside n, e, d [m] the rows carry the
    estimate's ``latitude``, ``longitude`` [deg] and ``altitude_m`` (WGS-84 ellipsoidal height
    [m]): the model's projection inverted at the datum (:func:`to_geodetic`)."""

    def __init__(self, path: Path, mode_names: tuple[str, ...]):
        self.mode_names = mode_names
        self._file = open(path, "w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(["t_s", "n_m", "e_m", "d_m", "latitude", "longitude", "altitude_m",
                            "psi_deg", "sigma_n_m", "sigma_e_m", "sigma_d_m", "sigma_psi_deg",
                            "map_mode", *[f"p_{m}" for m in mode_names],
                            "nis", "source"])
        self.count = 0
        self.track = Decimated()

    def add(self, est, datum: geodesy.Datum, projection: str) -> None:
        """Write one estimate, in the NED frame of the model's ``projection`` at ``datum``."""
        sig = np.sqrt(np.clip(np.diag(est.P), 0.0, None))
        lat, lon, h = geodesy.model_ned_to_geodetic(*est.x[:3], datum, projection)
        self._csv.writerow([f"{est.t:.6f}", *(f"{v:.4f}" for v in est.x[:3]),
                            f"{float(lat):.9f}", f"{float(lon):.9f}", f"{float(h):.4f}",
                            f"{math.degrees(est.x[3]):.4f}", *(f"{v:.4f}" for v in sig[:3]),
                            f"{math.degrees(sig[3]):.4f}", est.map_mode_name,
                            *(f"{p:.6f}" for p in est.mode_probabilities),
                            "" if est.innovation_nis is None else f"{est.innovation_nis:.4f}",
                            est.diagnostics.get("source", "")])
        self.count += 1
        self.track.add((float(est.t), *(float(v) for v in est.x[:3]),
                        *(float(p) for p in est.mode_probabilities)))

    def close(self) -> None:
        self._file.close()


def truth_metrics(est_t, est_x, est_mode, mode_names, truth_t, truth_x, mode_t, mode_names_true):
    """RMSE [m, deg] of the estimates against the truth interpolated at their times, and the
    fraction of estimates whose MAP mode is the true mode. Estimates outside the truth's time
    span are ignored. Returns a dict, empty without overlap."""
    est_t, est_x = np.asarray(est_t), np.asarray(est_x)  # (K,), (K, 4)
    truth_t, truth_x = np.asarray(truth_t), np.asarray(truth_x)  # (T,), (T, 4)
    if est_t.size == 0 or truth_t.size < 2:
        return {}
    keep = (est_t >= truth_t[0]) & (est_t <= truth_t[-1])
    if not keep.any():
        return {}
    t = est_t[keep]
    ref = np.column_stack([np.interp(t, truth_t, truth_x[:, i]) for i in range(3)]
                          + [np.interp(t, truth_t, np.unwrap(truth_x[:, 3]))])
    err = est_x[keep, :3] - ref[:, :3]
    # wrapped through the unit circle; frames.wrap_pi would change the last digit of rmse_psi_deg
    dpsi = np.degrees(np.angle(np.exp(1j * (est_x[keep, 3] - ref[:, 3]))))
    rmse = np.sqrt(np.mean(err**2, axis=0))  # (3,)
    out = {"compared": int(keep.sum()), "rmse_n_m": float(rmse[0]), "rmse_e_m": float(rmse[1]),
           "rmse_d_m": float(rmse[2]), "rmse_psi_deg": float(np.sqrt(np.mean(dpsi**2)))}
    if mode_t:
        idx = np.clip(np.searchsorted(np.asarray(mode_t), t, side="right") - 1, 0, len(mode_t) - 1)
        true_names = np.asarray(mode_names_true)[idx]
        est_names = np.asarray(mode_names)[np.asarray(est_mode)[keep]]
        out.update(mode_agreement(float(np.mean(true_names == est_names)), mode_names, set(mode_names_true)))
    return out


def plot_track(path: Path, log: EstimateLog, fixes_ned: np.ndarray, truth_t, truth_x, title: str,
               smoothed=None) -> None:
    """track.png: plan view (fixes, estimate, truth), height above the datum, mode probabilities;
    ``smoothed`` (``smoothing.SmoothedTrack`` or None): its track beside the estimate's, and its
    mode probabilities dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    track = log.track.array(4 + len(log.mode_names))
    t0 = track[0, 0]
    t = track[:, 0] - t0  # plotted from the first estimate [s]
    x = track[:, 1:4]
    truth_t = np.asarray(truth_t) - t0
    fig = plt.figure(figsize=(15, 7.5))
    grid = fig.add_gridspec(2, 2, width_ratios=[1.1, 1.0])
    axes = [fig.add_subplot(grid[:, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])]
    ax = axes[0]
    if len(fixes_ned):
        ax.plot(fixes_ned[:, 2], fixes_ned[:, 1], ".", ms=3, color="0.6", label="fixes")
    if len(truth_t):
        ax.plot(truth_x[:, 1], truth_x[:, 0], "-", color="k", lw=1, label="truth")
    ax.plot(x[:, 1], x[:, 0], "-", color="C3", lw=1.2, label="estimate")
    if smoothed is not None:
        ax.plot(smoothed.x[:, 1], smoothed.x[:, 0], "-", color="C0", lw=1.0, label="smoothed")
    ax.set(xlabel="east [m]", ylabel="north [m]", title=title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best")
    ax = axes[1]
    if len(fixes_ned):
        ax.plot(fixes_ned[:, 0] - t0, -fixes_ned[:, 3], ".", ms=3, color="0.6", label="fixes")
    if len(truth_t):
        ax.plot(truth_t, -truth_x[:, 2], "-", color="k", lw=1, label="truth")
    ax.plot(t, -x[:, 2], "-", color="C3", lw=1.2, label="estimate")
    if smoothed is not None:
        ax.plot(smoothed.t - t0, -smoothed.x[:, 2], "-", color="C0", lw=1.0, label="smoothed")
    ax.set(xlabel="time since the first estimate [s]", ylabel="height above datum (-d) [m]")
    ax.legend(loc="best")
    ax = axes[2]
    probs = track[:, 4:]
    for i, name in enumerate(log.mode_names):
        ax.plot(t, probs[:, i], lw=1.2, color=f"C{i}", label=name)
        if smoothed is not None:
            ax.plot(smoothed.t - t0, smoothed.alpha[:, i], "--", lw=1.0, color=f"C{i}")
    if smoothed is not None:
        ax.set_title("mode probabilities: filtered (solid), smoothed (dashed)")
    ax.set(xlabel="time since the first estimate [s]", ylabel="mode probability", ylim=(-0.02, 1.02))
    ax.legend(loc="best", ncol=len(log.mode_names))
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ------------------------------------------------------------------------------ truth
def to_model_ned(lat_deg, lon_deg, h_m, datum: geodesy.Datum, projection: str):
    """Geodetic -> (n, e, d) [m] in the model's projection at ``datum`` (the estimator's frame)."""
    return geodesy.projection_to_ned(projection)(lat_deg, lon_deg, h_m, datum)


def horizontal_ne(lat_deg, lon_deg, datum: geodesy.Datum, projection: str):
    """(n, e) [m] of geodetic positions put at the datum's height: the one horizontal frame in
    which estimates and fixes are compared. The n, e of a point depend on its height (the
    local vertical tilts by distance / R against the datum's), so an estimate 5 km up and 60 km
    from the datum is ~50 m off the n, e of a fix below it computed without height."""
    lat_deg = np.asarray(lat_deg, float)
    n, e, _ = to_model_ned(lat_deg, lon_deg, np.full(lat_deg.shape, datum.h_m), datum, projection)
    return n, e


def estimate_horizontal_ne(n, e, d, datum: geodesy.Datum, projection: str):
    """(n, e) [m] of estimates (n, e, d in the model frame) in :func:`horizontal_ne`'s frame."""
    lat, lon, _ = geodesy.model_ned_to_geodetic(n, e, d, datum, projection)
    return horizontal_ne(lat, lon, datum, projection)


def fix_to_model_ned(lat_deg, lon_deg, alt_m, datum: geodesy.Datum, projection: str):
    """A fix's (n, e, d) [m] as :func:`to_model_ned`; a NaN altitude (REP 145: none) is put at
    the datum's height, so n and e stay defined (d is then 0)."""
    h = np.where(np.isfinite(alt_m), alt_m, datum.h_m)
    return to_model_ned(lat_deg, lon_deg, h, datum, projection)


def truth_in_model_frame(t: np.ndarray, x_tp: np.ndarray, truth_datum: geodesy.Datum,
                         datum: geodesy.Datum, projection: str) -> np.ndarray:
    """Truth (T, 4) recorded in the tangent plane at ``truth_datum`` (``/truth/pose``) -> the
    estimator's frame (projection at ``datum``). psi becomes the track azimuth of the converted
    track (finite differences), unless the frame is the recorded one."""
    if projection == "tangent_plane" and truth_datum == datum:
        return x_tp
    lat, lon, h = geodesy.ned_to_geodetic(x_tp[:, 0], x_tp[:, 1], x_tp[:, 2], truth_datum)
    n, e, d = to_model_ned(lat, lon, h, datum, projection)
    if len(t) < 2:
        return np.column_stack([n, e, d, x_tp[:, 3]])
    psi = wrap_2pi(np.arctan2(np.gradient(e, t), np.gradient(n, t)))
    return np.column_stack([n, e, d, psi])


def fix_follow_rms(est_t: np.ndarray, est_x: np.ndarray, fixes_ned: np.ndarray) -> float:
    """Horizontal RMS distance [m] between each fix (after the first estimate) and the
    estimate interpolated at the fix's stamp."""
    keep = (fixes_ned[:, 0] >= est_t[0]) & (fixes_ned[:, 0] <= est_t[-1])
    if not keep.any():
        return float("nan")
    f = fixes_ned[keep]
    n = np.interp(f[:, 0], est_t, est_x[:, 0])
    e = np.interp(f[:, 0], est_t, est_x[:, 1])
    return float(np.sqrt(np.mean((n - f[:, 1]) ** 2 + (e - f[:, 2]) ** 2)))


# ---------------------------------------------------------------------------- summary
def format_summary(s: dict) -> str:
    """The printed summary (a few lines)."""
    lines = [f"shepf-replay: {s['input']}"]
    lines += [f"  note: {n}" for n in s["notes"]]
    lines.append("  topics: " + ", ".join(f"{r}={t}" for r, t in s["topics"].items()))
    speed = f"{s['speedup']:.0f}x real time" if s["speedup"] else "-"
    method = f"{s['method']} ({s['particles']} particles)" if s["method"] == "asr_upf" else s["method"]
    lines.append(f"  recording {s['duration_s']:.1f} s replayed in {s['wall_s']:.1f} s ({speed}); "
                 f"{method}, model {s['model']}, {s['rate_hz']:g} Hz grid")
    used = ", ".join(f"{k} {v}" for k, v in s["messages_used"].items())
    lines.append("  messages used: " + (used or "none"))
    if s.get("velocity_from_fixes"):
        derived, distrusted = s["velocity_from_fixes"], s.get("velocity_from_fixes_distrusted", 0)
        why = []
        if derived > distrusted:
            why.append(f"{derived - distrusted} with no velocity sample for {FIX_VELOCITY_AFTER_S:g} s")
        if distrusted:
            why.append(f"{distrusted} with the velocity input distrusted: it disagrees with the fixes")
        lines.append(f"  velocity derived from the fixes at {derived} fixes ({'; '.join(why)})")
    rejected = s["rejected"]
    lines.append("  rejected: " + (", ".join(f"{k} {v}" for k, v in rejected.items()) or "none"))
    if s["corrupt_skipped"]:
        corrupt = ", ".join(f"{k} {v}" for k, v in s["corrupt_skipped"].items())
        lines.append("  corrupt messages skipped: " + corrupt)
    restarts = ", ".join(f"{k} {v}" for k, v in s.get("restarts", {}).items())
    withheld = s.get("estimates_withheld", 0)
    lines.append(f"  estimates: {s['estimates']} (filter started {s['initializations']} time(s)"
                 + (f"; restarts: {restarts}" if restarts else "")
                 + (f"; {withheld} more of refuted starts left out" if withheld else "")
                 + f"); datum {s['datum']}")
    m = s["truth"]
    if "rmse_n_m" in m:
        modes = ""
        if m.get("modes_not_comparable"):
            modes = "; MAP mode not comparable (the recording's truth modes are not the model's)"
        elif "mode_accuracy" in m:
            modes = f"; MAP mode correct {100 * m['mode_accuracy']:.1f} %"
        lines.append(f"  RMSE vs truth: n {m['rmse_n_m']:.2f} m, e {m['rmse_e_m']:.2f} m, "
                     f"d {m['rmse_d_m']:.2f} m, psi {m['rmse_psi_deg']:.2f} deg{modes}")
    if "fix_follow_rms_m" in m:
        lines.append(f"  horizontal RMS distance estimate - fixes: {m['fix_follow_rms_m']:.2f} m")
    if "smoothing" in s:
        sm = s["smoothing"]
        lines.append(f"  smoothed: {sm['estimates']} estimates ({sm['segments']} filter run(s)), "
                     f"{sm['stored_mb']:.1f} MB of step records, backward pass {sm['backward_s']:.1f} s; "
                     f"peak memory {sm['peak_memory_mb']:.0f} MB")
        st = sm["truth"]
        if "rmse_n_m" in st:
            lines.append(f"  smoothed RMSE vs truth: n {st['rmse_n_m']:.2f} m, e {st['rmse_e_m']:.2f} m, "
                         f"d {st['rmse_d_m']:.2f} m, psi {st['rmse_psi_deg']:.2f} deg")
    out = s["outputs"]
    plot = f", {out['plot']}" if out["plot"] else ""
    lines.append(f"  outputs: {out['bag']} (rosbag2), {out['csv']}{plot}")
    if s["interrupted"]:
        lines.append("  interrupted: the outputs hold the part replayed so far")
    return "\n".join(lines)
