"""Evaluation metrics of docs/EVALUATION.md: yaw error, flips, responsiveness, jitter, lag, direction fidelity, foot skate, contacts.

Every function takes plain arrays and returns plain floats/ints/dicts (JSON
ready). Angles are degrees, times seconds, positions metres in Blender world
(Z up; "horizontal" is the X–Y plane).
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .coords import wrap_deg


def _paired(a, b, what: str) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ConfigError(f"{what}: estimate {a.shape} and truth {b.shape} differ in shape")
    return a, b


def yaw_offset(estimate_deg, truth_deg) -> float:
    """The median of ``wrap(ψ − ψ_gt)`` (degrees): the offset used on real pairs, where no camera pose is known."""
    e, g = _paired(estimate_deg, truth_deg, "yaw_offset")
    d = wrap_deg(e - g)
    d = d[np.isfinite(d)]
    if d.size == 0:
        raise ConfigError("yaw_offset: no frame has both an estimate and a truth")
    # Median on the circle: centre on the circular mean first so values near ±180 do not split.
    centre = np.degrees(np.arctan2(np.sin(np.radians(d)).mean(), np.cos(np.radians(d)).mean()))
    return float(wrap_deg(centre + np.median(wrap_deg(d - centre))))


def yaw_error(estimate_deg, truth_deg, *, offset_deg: float | None = None) -> dict:
    """``|wrap(ψ − ψ_gt − offset)|``: ``{"median", "p95", "max", "offset", "frames"}`` in degrees.

    In simulation pass the offset known from the camera pose (never fitted);
    with ``offset_deg=None`` it is the median difference (real pairs).
    NaN frames are left out.
    """
    e, g = _paired(estimate_deg, truth_deg, "yaw_error")
    off = yaw_offset(e, g) if offset_deg is None else float(offset_deg)
    err = np.abs(wrap_deg(e - g - off))
    err = err[np.isfinite(err)]
    if err.size == 0:
        raise ConfigError("yaw_error: no frame has both an estimate and a truth")
    return {"median": float(np.median(err)), "p95": float(np.percentile(err, 95)), "max": float(err.max()),
            "offset": off, "frames": int(err.size)}


def _window_ranges(times: np.ndarray, values: np.ndarray, window_s: float) -> np.ndarray:
    """For each frame i, ``max − min`` of ``values`` over frames with ``t_i <= t < t_i + window_s``."""
    end = np.searchsorted(times, times + window_s, side="left")
    out = np.empty(len(times))
    for i in range(len(times)):
        seg = values[i:max(end[i], i + 1)]
        out[i] = np.nanmax(seg) - np.nanmin(seg)
    return out


def _unwrap_deg(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    ok = np.isfinite(a)
    out = a.copy()
    if ok.any():
        out[ok] = np.degrees(np.unwrap(np.radians(a[ok])))
    return out


def flips(times, estimate_deg, truth_deg, *, window_s: float = 0.5, estimate_move_deg: float = 90.0,
          truth_move_deg: float = 30.0) -> dict:
    """Flips: 0.5 s windows in which the estimate moves > 90° while the truth moves < 30°.

    Both yaws are unwrapped first. Overlapping flagged windows are one flip, so
    a flip spread over a few frames counts once. Returns ``{"count",
    "times"}`` (start time of each flip).
    """
    t = np.asarray(times, dtype=np.float64)
    e, g = _paired(estimate_deg, truth_deg, "flips")
    if t.shape != e.shape:
        raise ConfigError(f"flips: times {t.shape} and yaws {e.shape} differ in shape")
    e, g = _unwrap_deg(e), _unwrap_deg(g)
    flagged = (_window_ranges(t, e, window_s) > estimate_move_deg) & (_window_ranges(t, g, window_s) < truth_move_deg)
    starts = []
    last_end = -np.inf
    for i in np.flatnonzero(flagged):
        if t[i] >= last_end:
            starts.append(float(t[i]))
        last_end = t[i] + window_s
    return {"count": len(starts), "times": starts}


def true_turns(times, truth_deg, *, turn_deg: float = 90.0) -> list[tuple[int, int]]:
    """``[(start, end)]`` frame indices of each completed true turn of ``turn_deg``.

    Scanning forward, a turn completes at the first frame whose (unwrapped)
    truth is ``turn_deg`` away from the lowest or highest value since the last
    completed turn; it starts at that extreme.
    """
    g = _unwrap_deg(truth_deg)
    turns = []
    j = 0
    while j < len(g):
        lo_i = hi_i = j
        found = None
        for i in range(j, len(g)):
            if not np.isfinite(g[i]):
                continue
            if not np.isfinite(g[lo_i]) or g[i] < g[lo_i]:
                lo_i = i
            if not np.isfinite(g[hi_i]) or g[i] > g[hi_i]:
                hi_i = i
            if g[i] - g[lo_i] >= turn_deg:
                found = (lo_i, i)
                break
            if g[hi_i] - g[i] >= turn_deg:
                found = (hi_i, i)
                break
        if found is None:
            break
        turns.append(found)
        j = found[1]
    return turns


def responsiveness(times, estimate_deg, truth_deg, *, turn_deg: float = 90.0, within_s: float = 0.5,
                   fraction: float = 0.8) -> dict:
    """After each true 90° turn completes, does the estimate show ≥ 80 % of it within 0.5 s?

    For a turn from frame a to b with true change Δ, the estimate's change
    since a, measured along Δ, is taken at its best over ``[t_b, t_b + 0.5 s]``.
    Returns ``{"turns", "met", "passed", "worst_fraction", "fractions"}``;
    ``passed`` needs at least one turn and every turn met (a frozen filter fails).
    """
    t = np.asarray(times, dtype=np.float64)
    e, g = _paired(estimate_deg, truth_deg, "responsiveness")
    e, g = _unwrap_deg(e), _unwrap_deg(g)
    shown = []
    for a, b in true_turns(t, g, turn_deg=turn_deg):
        delta = g[b] - g[a]
        end = np.searchsorted(t, t[b] + within_s, side="right")
        moved = (e[b:end] - e[a]) * np.sign(delta)
        best = np.nanmax(moved) if np.isfinite(moved).any() else 0.0
        shown.append(float(best / abs(delta)))
    met = sum(s >= fraction for s in shown)
    return {"turns": len(shown), "met": int(met), "passed": bool(shown) and met == len(shown),
            "worst_fraction": float(min(shown)) if shown else None, "fractions": shown}


def second_differences(positions, states=None, *, times=None, min_state: int = 1,
                       gap_tolerance: float = 0.25) -> np.ndarray:
    """Squared length of each joint's second difference, ``(F − 2, J)`` metres² per frame⁴; NaN where left out.

    A second difference uses a joint on three consecutive frames; it is left
    out where the joint is NaN or its state is below ``min_state`` on any of
    them (1: inferred counts, 2: tracked only). With ``times (F,)`` seconds,
    second differences across a dropped or repeated frame (an interval more
    than ``gap_tolerance`` away from the take's median interval) are left out
    too: unequal steps would turn plain motion into "jitter".
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim == 2:
        p = p[:, None, :]
    if p.ndim != 3 or p.shape[-1] != 3 or len(p) < 3:
        raise ConfigError(f"jitter: expected positions (F >= 3, J, 3), got {p.shape}")
    if states is not None:
        st = np.asarray(states).reshape(p.shape[:2])
        p = np.where((st >= min_state)[..., None], p, np.nan)
    d2 = p[2:] - 2.0 * p[1:-1] + p[:-2]
    if times is not None:
        t = np.asarray(times, dtype=np.float64)
        if t.shape != (len(p),):
            raise ConfigError(f"jitter: times {t.shape} do not match {len(p)} frames")
        dt = np.diff(t)
        regular = np.abs(dt - np.median(dt)) <= gap_tolerance * np.median(dt)
        d2 = np.where((regular[1:] & regular[:-1])[:, None, None], d2, np.nan)
    return np.sum(d2 * d2, axis=-1)


def jitter(positions, states=None, *, times=None, min_state: int = 1, gap_tolerance: float = 0.25) -> float:
    """RMS of the second difference of joint positions (docs/EVALUATION.md), metres per frame²: ``(F, J, 3)`` or ``(F, 3)``.

    Which second differences count: ``second_differences``.
    """
    sq = second_differences(positions, states, times=times, min_state=min_state, gap_tolerance=gap_tolerance)
    sq = sq[np.isfinite(sq)]
    if sq.size == 0:
        raise ConfigError("jitter: no joint is valid on three consecutive frames")
    return float(np.sqrt(sq.mean()))


def lag_frames(reference, signal, *, max_shift: int = 10) -> int:
    """The shift (frames) that best aligns ``signal`` to ``reference`` by cross-correlation; > 0 = signal lags.

    Arrays ``(F, ...)``; every channel is demeaned and the correlations summed;
    NaN samples are ignored.
    """
    r = np.asarray(reference, dtype=np.float64).reshape(len(reference), -1)
    s = np.asarray(signal, dtype=np.float64).reshape(len(signal), -1)
    if r.shape != s.shape:
        raise ConfigError(f"lag_frames: reference {r.shape} and signal {s.shape} differ in shape")
    r = r - np.nanmean(r, axis=0)
    s = s - np.nanmean(s, axis=0)
    best, best_k = -np.inf, 0
    n = len(r)
    for k in range(-max_shift, max_shift + 1):
        a = r[max(0, -k): n - max(0, k)]
        b = s[max(0, k): n - max(0, -k)]
        prod = a * b
        score = np.nanmean(prod) if np.isfinite(prod).any() else -np.inf
        if score > best:
            best, best_k = score, k
    return int(best_k)


def time_lag(ref_times, ref_signal, times, signal, *, max_lag_s: float = 2.0, step_s: float = 1.0 / 60.0) -> float:
    """Seconds to add to ``times`` so ``signal`` lines up with ``ref_signal`` (normalised cross-correlation).

    Both scalar signals are resampled on a common ``step_s`` grid (linear
    interpolation); use it to time-align streams at different rates (KERAAL's
    Vicon runs at about twice the Kinect's rate).
    """
    rt, rs = np.asarray(ref_times, float), np.asarray(ref_signal, float)
    st_, ss = np.asarray(times, float), np.asarray(signal, float)
    okr, oks = np.isfinite(rs), np.isfinite(ss)
    if okr.sum() < 4 or oks.sum() < 4:
        raise ConfigError("time_lag: each signal needs at least four finite samples")
    rt, rs, st_, ss = rt[okr], rs[okr], st_[oks], ss[oks]
    grid = np.arange(min(rt[0], st_[0]) - max_lag_s, max(rt[-1], st_[-1]) + max_lag_s, step_s)
    a = np.interp(grid, rt, rs, left=np.nan, right=np.nan)
    best, best_lag = -np.inf, 0.0
    for lag in np.arange(-max_lag_s, max_lag_s + step_s / 2, step_s):
        b = np.interp(grid, st_ + lag, ss, left=np.nan, right=np.nan)
        ok = np.isfinite(a) & np.isfinite(b)
        if ok.sum() < 10:
            continue
        x, y = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
        den = np.sqrt((x * x).sum() * (y * y).sum())
        score = (x * y).sum() / den if den > 0 else -np.inf
        if score > best:
            best, best_lag = score, float(lag)
    return best_lag


def direction_angles(output_dirs, input_dirs) -> np.ndarray:
    """Angle (degrees) between each output bone direction and its input segment direction, ``(..., 3) -> (...)``.

    Computed with ``atan2(|a × b|, a · b)`` (accurate near 0° and 180°); zero-length or NaN vectors give NaN.
    """
    a, b = _paired(output_dirs, input_dirs, "direction_angles")
    if a.shape[-1] != 3:
        raise ConfigError(f"direction_angles: expected (..., 3) vectors, got {a.shape}")
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.sum(a * b, axis=-1)
    ang = np.degrees(np.arctan2(cross, dot))
    degenerate = (np.linalg.norm(a, axis=-1) < 1e-12) | (np.linalg.norm(b, axis=-1) < 1e-12)
    return np.where(degenerate, np.nan, ang)


def direction_fidelity(output_dirs, input_dirs) -> dict:
    """Summary of :func:`direction_angles`: ``{"median", "p95", "max", "count"}`` degrees over finite pairs."""
    ang = direction_angles(output_dirs, input_dirs).ravel()
    ang = ang[np.isfinite(ang)]
    if ang.size == 0:
        raise ConfigError("direction_fidelity: no bone has both directions")
    return {"median": float(np.median(ang)), "p95": float(np.percentile(ang, 95)), "max": float(ang.max()),
            "count": int(ang.size)}


def foot_skate(times, foot_positions, contacts) -> float:
    """Mean horizontal speed (m/s) of a foot while in contact: ``foot_positions (F, 3)``, ``contacts (F,)`` bool.

    Speeds are per interval between consecutive frames both in contact.
    Returns 0.0 when the foot is never in contact for two frames in a row.
    """
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(foot_positions, dtype=np.float64)
    c = np.asarray(contacts, dtype=bool)
    if p.shape != (len(t), 3) or c.shape != t.shape:
        raise ConfigError(f"foot_skate: expected times (F,), positions (F, 3), contacts (F,); got "
                          f"{t.shape}, {p.shape}, {c.shape}")
    both = c[1:] & c[:-1]
    dt = np.diff(t)
    step = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
    ok = both & (dt > 0) & np.isfinite(step)
    if not ok.any():
        return 0.0
    return float(np.mean(step[ok] / dt[ok]))


def contact_scores(predicted, truth) -> dict:
    """Contact detection against the truth's contacts: ``{"precision", "recall", "f1"}`` over frames (any shape).

    A detector that never fires has precision 1 (nothing wrong claimed) and
    recall 0; one that is always on has recall 1 and precision = the contact rate.
    """
    p, g = np.asarray(predicted, dtype=bool), np.asarray(truth, dtype=bool)
    if p.shape != g.shape:
        raise ConfigError(f"contact_scores: predicted {p.shape} and truth {g.shape} differ in shape")
    tp = int(np.sum(p & g))
    fp = int(np.sum(p & ~g))
    fn = int(np.sum(~p & g))
    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp / (tp + fn) if tp + fn else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"precision": float(precision), "recall": float(recall), "f1": float(f1)}


def angle_std_deg(yaw_deg) -> float:
    """Standard deviation (degrees) of an unwrapped yaw signal, NaN ignored."""
    return float(np.nanstd(_unwrap_deg(yaw_deg)))


__all__ = [
    "wrap_deg", "yaw_offset", "yaw_error", "flips", "true_turns", "responsiveness", "second_differences", "jitter",
    "lag_frames", "time_lag", "direction_angles", "direction_fidelity", "foot_skate", "contact_scores",
    "angle_std_deg",
]
