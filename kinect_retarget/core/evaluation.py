"""Array-level evaluation of the turning filter and the smoothers (docs/EVALUATION.md); the eval CLI feeds it files.

Everything here takes canonical bodies already in Blender world (``(F, 25, 3)``
metres, states ``(F, 25)``) and yaw truths in degrees (docs/DESIGN.md#yaw) and
returns JSON-ready dicts. File reading, simulation and printing live in
``kinect_retarget.cli.eval``.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from . import metrics
from .skeleton import J
from .smoothing import make_smoother, smooth_track
from .turning import TurningSettings, run_filter

TURNING_ROWS = ("raw_hips", "raw_shoulders", "paper", "paper_calibrated", "robust", "robust_no_still")
"""Rows of the turning table: the hip and shoulder lines' own angle on the sensor's labels, then the filters."""

ROW_SETTINGS = {"robust_no_still": ("robust", {"vibration_compensation": False})}
"""Rows that are a variant with settings changed: ``row -> (variant, overrides)``. ``robust_no_still``
is the robust variant without the still-performer compensation (``L_loss``), shown beside it
because the compensation the issue asks for costs yaw accuracy while the performer sways."""

_RAW_FIELD = {"raw_hips": "raw_yaw_deg", "raw_shoulders": "raw_chest_yaw_deg"}


def score_yaw(times, estimate_deg, truth_deg, *, offset_deg: float | None) -> dict:
    """``{"median", "p95", "max", "offset", "flips", "flip_times", "turns", "turns_met", "responsive",
    "worst_fraction"}`` for one yaw estimate against its truth (both ``(F,)`` degrees, unwrapped or not)."""
    err = metrics.yaw_error(estimate_deg, truth_deg, offset_deg=offset_deg)
    shifted = np.asarray(estimate_deg, dtype=np.float64) - err["offset"]
    fl = metrics.flips(times, shifted, truth_deg)
    rs = metrics.responsiveness(times, shifted, truth_deg)
    return {"median": err["median"], "p95": err["p95"], "max": err["max"], "offset": err["offset"],
            "flips": fl["count"], "flip_times": fl["times"], "turns": rs["turns"], "turns_met": rs["met"],
            "responsive": rs["passed"], "worst_fraction": rs["worst_fraction"]}


def filter_outputs(times, positions, states, *, swaps: bool, variants=("paper", "paper_calibrated", "robust"),
                   **overrides) -> dict[str, dict]:
    """``{row: run_filter output}`` for each variant (or ``ROW_SETTINGS`` row) on one performer's take."""
    out = {}
    for row in variants:
        variant, extra = ROW_SETTINGS.get(row, (row, {}))
        out[row] = run_filter(times, positions, states,
                              TurningSettings(variant=variant, swaps=swaps, **{**overrides, **extra}))
    return out


def turning_table(times, positions, states, truth_deg, *, offset_deg: float | None, swaps: bool = True,
                  rows=TURNING_ROWS, estimate_field: str = "yaw_deg", keep_errors: bool = False,
                  **overrides) -> dict[str, dict]:
    """Score each row of ``TURNING_ROWS`` against ``truth_deg (F,)`` (the truth sampled at ``times``).

    ``offset_deg``: the known offset (simulation) or None (real pairs: the
    median difference). ``estimate_field``: ``"yaw_deg"`` (root) or
    ``"chest_yaw_deg"`` (compare with a chest truth; the raw rows then use the
    shoulder line for both). ``keep_errors`` adds each row's per-frame
    absolute errors ``(F,)`` under ``"_errors"`` (for pooling; not JSON).
    """
    t = np.asarray(times, dtype=np.float64)
    truth = np.asarray(truth_deg, dtype=np.float64)
    if truth.shape != t.shape:
        raise ConfigError(f"turning_table: truth {truth.shape} does not match times {t.shape}")
    variants = [r for r in rows if r not in _RAW_FIELD]
    outs = filter_outputs(t, positions, states, swaps=swaps, variants=variants or ("paper",), **overrides)
    any_out = next(iter(outs.values()))
    start = first_estimate(outs.values())
    t, truth = t[start:], truth[start:]
    table = {}
    for row in rows:
        if row in _RAW_FIELD:
            field = _RAW_FIELD[row] if estimate_field == "yaw_deg" else "raw_chest_yaw_deg"
            est = any_out[field][start:]
        else:
            est = outs[row][estimate_field][start:]
        table[row] = score_yaw(t, est, truth, offset_deg=offset_deg)
        table[row]["unscored_start_frames"] = start
        if keep_errors:
            table[row]["_errors"] = np.abs(metrics.wrap_deg(np.asarray(est) - truth - table[row]["offset"]))
    return table


def first_estimate(outputs) -> int:
    """Index of the first frame every ``run_filter`` output in ``outputs`` has an estimate for.

    Before the sensor has shown a usable body (shoulders and hips) a filter
    has nothing to estimate from and reports placeholders (``estimated`` 0);
    those leading frames are left out of the score for every row alike.
    """
    start = 0
    for out in outputs:
        est = np.asarray(out["estimated"], dtype=bool)
        if not est.any():
            raise ConfigError("turning_table: the take never shows a usable body (shoulders and hips)")
        start = max(start, int(np.argmax(est)))
    return start


def still_compensation(times, positions, states, *, swaps: bool = True, variants=("paper", "paper_calibrated",
                                                                                   "robust"),
                       window: tuple[int, int] | None = None) -> dict[str, dict]:
    """Standard deviation (degrees) of the filtered root yaw with and without ``L_loss``, per variant.

    The filter runs over the whole take; the spread is measured over frames
    ``window = (start, stop)`` (default: all), meant to be a stretch where the
    performer stands still. ``ratio`` is without / with (the issue asks for ≥ 3).
    """
    sl = slice(None) if window is None else slice(*window)
    out = {}
    for v in variants:
        on = run_filter(times, positions, states, TurningSettings(variant=v, swaps=swaps))
        off = run_filter(times, positions, states, TurningSettings(variant=v, swaps=swaps, vibration_compensation=False))
        s_on, s_off = metrics.angle_std_deg(on["yaw_deg"][sl]), metrics.angle_std_deg(off["yaw_deg"][sl])
        out[v] = {"std_with": s_on, "std_without": s_off, "ratio": (s_off / s_on) if s_on > 1e-3 else float("inf")}
    return out


TORSO = (J["SpineBase"], J["SpineMid"], J["SpineShoulder"], J["ShoulderLeft"], J["ShoulderRight"], J["HipLeft"],
         J["HipRight"])


def stillest_window(times, positions, *, seconds: float = 2.0) -> tuple[int, int, float]:
    """``(start, stop, range_m)``: the ``seconds``-long stretch where the torso joints move least.

    ``range_m`` is the largest peak-to-peak excursion of any torso joint
    coordinate over the stretch (metres).
    """
    t = np.asarray(times, dtype=np.float64)
    torso = np.asarray(positions, dtype=np.float64)[:, TORSO, :]
    n = int(np.searchsorted(t, t[0] + seconds))
    if n < 2 or n > len(t):
        raise ConfigError(f"stillest_window: the take is shorter than {seconds} s")
    best = (0, n, np.inf)
    for start in range(0, len(t) - n + 1):
        seg = torso[start:start + n]
        if not np.isfinite(seg).all():
            continue
        r = float(np.max(np.ptp(seg, axis=0)))
        if r < best[2]:
            best = (start, start + n, r)
    return best


SMOOTHER_ROWS = {
    "holt_default": ("holt", {"preset": "default"}),
    "holt_smooth": ("holt", {"preset": "smooth"}),
    "holt_sample_v2": ("holt", {"preset": "sample_v2"}),
    "one_euro": ("one_euro", {}),
}


def smoothing_table(times, positions, states=None, rows=SMOOTHER_ROWS) -> dict[str, dict]:
    """Jitter ratios (smoothed / raw) and lag (frames, best cross-correlation shift) per smoother.

    ``ratio``: docs/EVALUATION.md jitter over the whole take (every valid joint, as the
    issue's target is stated). Beside it, ``ratio_tracked``: only joints
    tracked on all three frames of a second difference and no second
    difference across a dropped frame (a measurement check: Kinect's inferred
    joints and the takes' few dropped frames are not the sensor's jitter);
    ``ratio_still``: the same on the take's stillest 2 s (pure sensor noise).

    Where the RMS comes from: ``raw_top5_share`` is the share of the raw
    take's squared second differences carried by its largest 5 % (Kinect v2
    thumb and hand-tip flicker, foot glitches and fast hand motion), and
    ``ratio_bulk`` the jitter ratio over the other 95 % (the same samples in
    the raw and the smoothed take). A diagnostic beside the headline ratio,
    not a replacement for it.
    """
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    raw = metrics.jitter(p, states)
    raw_sq = metrics.second_differences(p, states)
    cut = np.nanpercentile(raw_sq, 95)
    bulk = np.isfinite(raw_sq) & (raw_sq <= cut)
    top5_share = float(raw_sq[np.isfinite(raw_sq) & (raw_sq > cut)].sum() / np.nansum(raw_sq))
    raw_tracked = metrics.jitter(p, states, times=t, min_state=2)
    start, stop, _ = stillest_window(t, p)
    still = slice(start, stop)
    st_still = None if states is None else np.asarray(states)[still]
    raw_still = metrics.jitter(p[still], st_still, times=t[still], min_state=2)
    table = {}
    for name, (kind, params) in rows.items():
        smoothed = smooth_track(make_smoother(kind, **params), t, p, states)
        valid = np.isfinite(smoothed) & np.isfinite(p)
        ref = np.where(valid, p, np.nan)
        j = metrics.jitter(smoothed, states)
        j_tracked = metrics.jitter(smoothed, states, times=t, min_state=2)
        j_still = metrics.jitter(smoothed[still], st_still, times=t[still], min_state=2)
        sm_sq = metrics.second_differences(smoothed, states)
        both = bulk & np.isfinite(sm_sq)
        table[name] = {"jitter_raw": raw, "jitter": j, "ratio": j / raw,
                       "raw_top5_share": top5_share,
                       "ratio_bulk": float(np.sqrt(sm_sq[both].mean() / raw_sq[both].mean())),
                       "jitter_raw_tracked": raw_tracked, "ratio_tracked": j_tracked / raw_tracked,
                       "jitter_raw_still": raw_still, "ratio_still": j_still / raw_still,
                       "still_window_s": [float(t[start]), float(t[stop - 1])],
                       "lag_frames": metrics.lag_frames(ref, np.where(valid, smoothed, np.nan))}
    return table


def track_yaw_ar1(times, yaw_deg, *, accel_psd: float, noise_deg: float, rho: float = 0.95,
                  smooth: bool = False) -> np.ndarray:
    """Yaw ``(F,)`` degrees, unwrapped, from a Kalman filter that knows its reading's error is AR(1).

    State: yaw, yaw rate and the reading's error. The truth moves as a
    constant-velocity model driven by white angular acceleration of spectral
    density ``accel_psd`` (deg²/s³); the reading is yaw + error, the error an
    AR(1) process with correlation ``rho`` per median frame interval and
    standard deviation ``noise_deg`` (the simulator's hip noise is AR(1),
    docs/SIMULATOR.md). NaN readings only predict; innovations are wrapped.
    ``smooth``: the Rauch–Tung–Striebel smoother, which also uses the future
    (an evaluation bound, not a live filter). Used to bound what any filter
    of one line's yaw can gain (``eval all --sections turning_bound``).
    """
    t = np.asarray(times, dtype=np.float64)
    z = np.asarray(yaw_deg, dtype=np.float64)
    if t.shape != z.shape or t.ndim != 1 or len(t) < 2:
        raise ConfigError(f"track_yaw_ar1: times {t.shape} and yaw {z.shape} must be the same 1-D length >= 2")
    if accel_psd <= 0 or noise_deg <= 0 or not 0.0 <= rho < 1.0:
        raise ConfigError(f"track_yaw_ar1: need accel_psd > 0, noise_deg > 0, 0 <= rho < 1 "
                          f"(got {accel_psd}, {noise_deg}, {rho})")
    dt0 = float(np.median(np.diff(t)))
    h = np.array([1.0, 0.0, 1.0])
    x = np.zeros(3)
    cov = np.diag([1e6, 1e6, noise_deg ** 2])
    n = len(z)
    xs, covs, xp, covp, fs = (np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 3, 3)),
                              np.zeros((n, 3, 3)))
    started = False
    for i in range(n):
        if i:
            dt = max(t[i] - t[i - 1], 1e-6)
            r = rho ** (dt / dt0)
            f = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, r]])
            q = np.array([[dt ** 3 / 3, dt ** 2 / 2, 0.0], [dt ** 2 / 2, dt, 0.0], [0.0, 0.0, 0.0]]) * accel_psd
            q[2, 2] = noise_deg ** 2 * (1.0 - r * r)
            x, cov = f @ x, f @ cov @ f.T + q
            fs[i] = f
        xp[i], covp[i] = x, cov
        if np.isfinite(z[i]):
            if not started:
                x = np.array([z[i], 0.0, 0.0])
                started = True
            innovation = metrics.wrap_deg(z[i] - h @ x)
            gain = cov @ h / (h @ cov @ h + 1e-6)
            x = x + gain * innovation
            cov = cov - np.outer(gain, h @ cov)
        xs[i], covs[i] = x, cov
    if smooth:
        for i in range(n - 2, -1, -1):
            c = covs[i] @ fs[i + 1].T @ np.linalg.pinv(covp[i + 1])
            xs[i] = xs[i] + c @ (xs[i + 1] - xp[i + 1])
    return xs[:, 0]


def format_table(title: str, table: dict[str, dict], columns: list[tuple[str, str, str]]) -> str:
    """A plain-text table: ``columns`` are ``(key, header, format)`` tuples, rows are ``table``'s items."""
    heads = ["row"] + [h for _, h, _ in columns]
    lines = [[name] + [_cell(r.get(k), f) for k, _, f in columns] for name, r in table.items()]
    widths = [max(len(x) for x in col) for col in zip(heads, *lines)]
    fmt = "  ".join("{:<%d}" % w if i == 0 else "{:>%d}" % w for i, w in enumerate(widths))
    out = [title, fmt.format(*heads)] + [fmt.format(*line) for line in lines]
    return "\n".join(out)


def _cell(v, f: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    try:
        return format(v, f)
    except (TypeError, ValueError):
        return str(v)
