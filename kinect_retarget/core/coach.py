"""Coach mode (paper §6.4, "Personal Trainer"): follow a reference exercise, count and score repetitions.

Everything is computed on joint angles in the body's own frame (knee, hip and
elbow flexion, shoulder abduction and flexion, trunk rotation, flexion and
lateral bend), so standing at an angle to the camera costs no points. The
performer's motion is aligned to one repetition of the reference with a
*cyclic* dynamic time warping: every user frame advances the alignment by 0–3
reference frames (so a user up to three times faster, or as slow as they like,
still aligns), and the alignment may wrap from the reference's last frame to
its first — each wrap is one repetition. The same recursion runs online
(``OnlineCoach.push``, one column per frame) and offline (``score_take``, with
backtracking to find each repetition's stretch).

Scores: per body part ``100·exp(−deviation / tolerance)`` with the mean
absolute angle deviation over the aligned repetition; the overall score
weights each part by how much it moves in the reference, so an exercise is
judged on the joints it exercises. Angles in degrees, times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .skeleton import J

ANGLES = ("knee_flexion_left", "knee_flexion_right", "hip_flexion_left", "hip_flexion_right",
          "elbow_flexion_left", "elbow_flexion_right", "shoulder_elevation_left", "shoulder_elevation_right",
          "shoulder_forward_left", "shoulder_forward_right", "shoulder_outward_left", "shoulder_outward_right",
          "trunk_rotation", "trunk_flexion", "trunk_lateral")
PARTS = {
    "left knee": ("knee_flexion_left",), "right knee": ("knee_flexion_right",),
    "left hip": ("hip_flexion_left",), "right hip": ("hip_flexion_right",),
    "left elbow": ("elbow_flexion_left",), "right elbow": ("elbow_flexion_right",),
    "left shoulder": ("shoulder_elevation_left", "shoulder_forward_left", "shoulder_outward_left"),
    "right shoulder": ("shoulder_elevation_right", "shoulder_forward_right", "shoulder_outward_right"),
    "trunk": ("trunk_rotation", "trunk_flexion", "trunk_lateral"),
}
# What to say when an angle falls short of the reference (first) or overshoots it (second).
_HINTS = {
    "knee_flexion": ("bend more", "bend less"), "hip_flexion": ("bend more at the hip", "bend less at the hip"),
    "elbow_flexion": ("bend the elbow more", "straighten the elbow"),
    "shoulder_elevation": ("raise the arm higher", "lower the arm"),
    "shoulder_forward": ("bring the arm further forward", "take the arm further back"),
    "shoulder_outward": ("take the arm further out to the side", "keep the arm closer to the body"),
    "trunk_rotation": ("rotate further", "rotate less"), "trunk_flexion": ("lean forward more", "stay more upright"),
    "trunk_lateral": ("lean further to the side", "lean less to the side"),
}
_IDX = {a: i for i, a in enumerate(ANGLES)}
REFERENCE_FORMAT = "kinect_retarget.coach_reference"
REFERENCE_VERSION = 1


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-9, n, 1.0)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in degrees between vectors ``(..., 3)``, by atan2 (exact near 0° and 180°)."""
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.degrees(np.arctan2(cross, (a * b).sum(-1)))


def joint_angles(positions: np.ndarray) -> np.ndarray:
    """Body-frame joint angles ``(..., 15)`` in degrees (order ``ANGLES``) of canonical ``positions (..., 25, 3)``.

    Blender world positions (Z up); the body frame is x = right hip → left hip,
    z = the trunk (pelvis → shoulders) made orthogonal to x, forward = x × z.
    Flexions are 0 for a straight limb. The upper arm is described without
    a wrap-around anywhere in its range: elevation (0 hanging, 180 overhead)
    and how far it points forward and outward (−90…90). Trunk rotation is
    the shoulder line's yaw against the hip line about the trunk axis.
    """
    p = np.asarray(positions, float)
    g = lambda n: p[..., J[n], :]
    x = _unit(g("HipLeft") - g("HipRight"))
    trunk = g("SpineShoulder") - g("SpineBase")
    z = _unit(trunk - (trunk * x).sum(-1, keepdims=True) * x)
    fwd = np.cross(x, z)
    out = np.empty(p.shape[:-2] + (len(ANGLES),))
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        suffix = side.lower()
        thigh = g(f"Knee{side}") - g(f"Hip{side}")
        shank = g(f"Ankle{side}") - g(f"Knee{side}")
        upper = g(f"Elbow{side}") - g(f"Shoulder{side}")
        fore = g(f"Wrist{side}") - g(f"Elbow{side}")
        out[..., _IDX[f"knee_flexion_{suffix}"]] = _angle(thigh, shank)
        out[..., _IDX[f"hip_flexion_{suffix}"]] = _angle(-z, thigh)
        out[..., _IDX[f"elbow_flexion_{suffix}"]] = _angle(upper, fore)
        u = _unit(upper)
        out[..., _IDX[f"shoulder_elevation_{suffix}"]] = _angle(-z, upper)
        out[..., _IDX[f"shoulder_forward_{suffix}"]] = np.degrees(np.arcsin(np.clip((u * fwd).sum(-1), -1, 1)))
        out[..., _IDX[f"shoulder_outward_{suffix}"]] = np.degrees(np.arcsin(np.clip((u * x).sum(-1) * s, -1, 1)))
    sh = g("ShoulderLeft") - g("ShoulderRight")
    sx, sf = (sh * x).sum(-1), (sh * fwd).sum(-1)
    out[..., _IDX["trunk_rotation"]] = np.degrees(np.arctan2(-sf, sx))
    up = np.zeros_like(trunk)
    up[..., 2] = 1.0
    t = _unit(trunk)
    hip_fwd = _unit(np.cross(x, up))
    out[..., _IDX["trunk_flexion"]] = np.degrees(np.arctan2((t * hip_fwd).sum(-1), t[..., 2]))
    out[..., _IDX["trunk_lateral"]] = np.degrees(np.arctan2(-(t * x).sum(-1), t[..., 2]))
    return out


def _fill_gaps(a: np.ndarray) -> np.ndarray:
    """Angles ``(F, K)`` with NaN stretches (lost joints) filled by linear interpolation in time."""
    a = a.copy()
    idx = np.arange(len(a))
    for k in range(a.shape[1]):
        ok = np.isfinite(a[:, k])
        if ok.all():
            continue
        if not ok.any():
            a[:, k] = 0.0
            continue
        a[:, k] = np.interp(idx, idx[ok], a[ok, k])
    return a


def smooth(a: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average of ``(F, K)`` over ``width`` frames (edges use what exists)."""
    if width <= 1:
        return a
    kernel = np.ones(width)
    num = np.apply_along_axis(lambda c: np.convolve(c, kernel, "same"), 0, a)
    den = np.convolve(np.ones(len(a)), kernel, "same")[:, None]
    return num / den


def angle_series(times: np.ndarray, positions: np.ndarray, fps: float = 15.0) -> tuple[np.ndarray, np.ndarray]:
    """``(times (N,), angles (N, 15))`` resampled to ``fps`` and lightly smoothed (≈0.2 s)."""
    times = np.asarray(times, float)
    ang = _fill_gaps(joint_angles(positions))
    grid = np.arange(times[0], times[-1] + 1e-9, 1.0 / fps)
    out = np.stack([np.interp(grid, times, ang[:, k]) for k in range(ang.shape[1])], axis=1)
    return grid, smooth(out, max(1, int(round(0.2 * fps))))


@dataclass
class Reference:
    """One repetition of an exercise as angle curves; ``weights (15,)`` how much each angle matters."""

    name: str
    times: np.ndarray
    angles: np.ndarray
    fps: float = 15.0
    tolerance_deg: float = 20.0
    weights: np.ndarray = field(default=None)
    seated: bool = False

    def __post_init__(self):
        if self.weights is None:
            rng = np.ptp(self.angles, axis=0)
            self.weights = rng / max(rng.sum(), 1e-9)
        if self.seated:
            for a in ("knee_flexion_left", "knee_flexion_right", "hip_flexion_left", "hip_flexion_right"):
                self.weights[_IDX[a]] = 0.0
            self.weights = self.weights / max(self.weights.sum(), 1e-9)

    @property
    def length(self) -> int:
        return len(self.angles)

    def save(self, path) -> "Path":
        """Write the reference as ``.npz`` (arrays only, no pickle)."""
        from pathlib import Path

        path = Path(path)
        tmp = path.with_name(path.name + ".part.npz")
        np.savez(tmp, format=np.array(REFERENCE_FORMAT), version=np.array(REFERENCE_VERSION),
                 name=np.array(self.name), times=self.times, angles=self.angles, angle_names=np.array(ANGLES),
                 fps=np.array(self.fps), tolerance_deg=np.array(self.tolerance_deg), weights=self.weights,
                 seated=np.array(self.seated))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> "Reference":
        """Read a reference written by ``save``; ``ModelError`` for anything else. Never unpickles."""
        import zipfile

        from ..errors import ModelError

        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise
        except (ValueError, OSError, zipfile.BadZipFile, EOFError) as e:
            raise ModelError(f"{path}: not a coach reference (.npz) file ({e})") from None
        if str(d.get("format", "")) != REFERENCE_FORMAT:
            raise ModelError(f"{path}: not a Kinect Retarget coach reference")
        if int(d.get("version", -1)) != REFERENCE_VERSION:
            raise ModelError(f"{path}: coach reference version {d.get('version')}; this add-on reads "
                             f"{REFERENCE_VERSION} — make it again from its take")
        try:
            names = tuple(str(n) for n in d["angle_names"])
            angles, times, weights = d["angles"], d["times"], d["weights"]
        except KeyError as e:
            raise ModelError(f"{path}: coach reference lacks {e}") from None
        if names != ANGLES or angles.ndim != 2 or angles.shape[1] != len(ANGLES) or len(times) != len(angles) \
                or weights.shape != (len(ANGLES),) or not np.isfinite(angles).all() or len(angles) < 4:
            raise ModelError(f"{path}: malformed coach reference (angles {angles.shape})")
        return cls(str(d["name"]), times.astype(float), angles.astype(float), float(d["fps"]),
                   float(d["tolerance_deg"]), weights.astype(float), bool(d["seated"]))

    def part_weights(self) -> dict[str, float]:
        return {part: float(sum(self.weights[_IDX[a]] for a in names)) for part, names in PARTS.items()}


def make_reference(name: str, times: np.ndarray, positions: np.ndarray, start: float | None = None,
                   end: float | None = None, *, fps: float = 15.0, seated: bool = False,
                   tolerance_deg: float = 20.0) -> Reference:
    """A reference repetition from canonical world ``positions (F, 25, 3)`` between ``start`` and ``end`` s."""
    t, a = angle_series(times, positions, fps)
    sel = np.ones(len(t), bool)
    if start is not None:
        sel &= t >= start
    if end is not None:
        sel &= t <= end
    if sel.sum() < 4:
        from ..errors import ConfigError

        raise ConfigError(f"reference {name!r}: the repetition {start}–{end} s holds fewer than 4 samples")
    return Reference(name, t[sel] - t[sel][0], a[sel], fps, tolerance_deg, seated=seated)


# ---------------------------------------------------------------- cyclic DTW

_STEPS = np.array([0, 1, 2, 3])
_STEP_COST = np.array([1.3, 1.0, 1.1, 1.3])  # staying or skipping costs a little more than keeping pace
_START_SPAN = 0.15  # a performance may start within the first 15 % of the repetition


def frame_cost(ref: Reference, angles: np.ndarray) -> np.ndarray:
    """Cost of matching user angles ``(..., 15)`` to every reference frame: ``(..., L)``, weighted mean |Δ|°."""
    w = ref.weights + 0.02  # every joint counts a little, the exercised ones most
    d = np.abs(np.asarray(angles)[..., None, :] - ref.angles)  # (..., L, 15)
    return (d * w).sum(-1) / w.sum()


class CyclicAligner:
    """Online cyclic DTW against a reference repetition: one ``step`` per user frame.

    State per reference frame j: the best cumulative cost of a path ending at j,
    how many repetitions that path has completed (wraps), and where its current
    repetition started (user frame index).
    """

    def __init__(self, ref: Reference):
        self.ref = ref
        self.cost = None
        self.wraps = None
        self.rep_start = None
        self.n = 0

    def step(self, angles: np.ndarray) -> tuple[int, int]:
        """Feed one user frame; returns ``(reference index, repetitions completed)`` of the best path."""
        c = frame_cost(self.ref, angles)
        L = self.ref.length
        if self.cost is None:
            start_ok = np.arange(L) < max(1, int(_START_SPAN * L))
            self.cost = np.where(start_ok, c, np.inf)
            self.wraps = np.zeros(L, dtype=int)
            self.rep_start = np.zeros(L, dtype=int)
        else:
            j = np.arange(L)
            cand = np.empty((len(_STEPS), L))
            wraps = np.empty((len(_STEPS), L), dtype=int)
            starts = np.empty((len(_STEPS), L), dtype=int)
            for k, s in enumerate(_STEPS):
                src = j - s
                crossed = src < 0
                src = src % L
                cand[k] = self.cost[src] + _STEP_COST[k] * c
                wraps[k] = self.wraps[src] + crossed
                starts[k] = np.where(crossed, self.n, self.rep_start[src])
            best = cand.argmin(0)
            self.cost = cand[best, j]
            self.wraps = wraps[best, j]
            self.rep_start = starts[best, j]
        self.n += 1
        jstar = int(np.argmin(self.cost))
        return jstar, int(self.wraps[jstar])

    def completed(self) -> int:
        """Repetitions completed so far: wraps, plus the current one once it is 80 % through."""
        jstar = int(np.argmin(self.cost))
        return int(self.wraps[jstar]) + int(jstar >= 0.8 * (self.ref.length - 1))


def align_offline(ref: Reference, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best cyclic alignment of a whole performance ``angles (N, 15)``.

    Returns ``(ref_index (N,), repetition (N,))``: the reference frame each user
    frame matches and which repetition (0-based) it belongs to.
    """
    n, L = len(angles), ref.length
    cost_all = frame_cost(ref, angles)  # (N, L)
    back = np.zeros((n, L), dtype=np.int8)
    start_ok = np.arange(L) < max(1, int(_START_SPAN * L))
    cost = np.where(start_ok, cost_all[0], np.inf)
    j = np.arange(L)
    for i in range(1, n):
        cand = np.stack([cost[(j - s) % L] + _STEP_COST[k] * cost_all[i] for k, s in enumerate(_STEPS)])
        best = cand.argmin(0)
        back[i] = best
        cost = cand[best, j]
    idx = np.empty(n, dtype=int)
    rep = np.zeros(n, dtype=int)
    cur = int(np.argmin(cost))
    wraps = 0
    for i in range(n - 1, -1, -1):
        idx[i] = cur
        rep[i] = wraps  # counted from the end; flipped below
        if i > 0:
            s = _STEPS[back[i, cur]]
            if cur - s < 0:
                wraps += 1
            cur = (cur - s) % L
    rep = wraps - rep
    return idx, rep


# ---------------------------------------------------------------- scoring


@dataclass
class RepScore:
    """One repetition: when, its score, each part's score and deviation, and the range of motion."""

    start: float
    end: float
    score: float
    parts: dict[str, float]
    deviation_deg: dict[str, float]
    rom: dict[str, tuple[float, float]]
    hint: str


def part_scores(ref: Reference, user: np.ndarray, ref_idx: np.ndarray) -> tuple[dict, dict, float]:
    """``(part score 0–100, part deviation °, overall)`` of user angles ``(M, 15)`` aligned to ``ref_idx (M,)``."""
    diff = np.abs(user - ref.angles[ref_idx])  # (M, 15)
    dev = diff.mean(0)
    parts, devs = {}, {}
    weights = ref.part_weights()
    total, wsum = 0.0, 0.0
    for part, names in PARTS.items():
        d = float(max(dev[_IDX[a]] for a in names))
        devs[part] = d
        parts[part] = float(100.0 * np.exp(-d / ref.tolerance_deg))
        w = weights[part] + 0.02
        total += w * parts[part]
        wsum += w
    return parts, devs, total / wsum


def hint_for(ref: Reference, user: np.ndarray, ref_idx: np.ndarray, parts: dict[str, float]) -> str:
    """Plain words for the worst-scoring part, e.g. ``"left knee: bend more"``."""
    weights = ref.part_weights()
    # The part whose shortfall costs the most: its lost points weighted by how much the exercise uses it.
    worst = max(PARTS, key=lambda p: (100.0 - parts[p]) * (weights[p] + 0.05))
    if parts[worst] >= 85.0:
        return "well done: keep going"
    names = PARTS[worst]
    diff = user - ref.angles[ref_idx]
    angle = max(names, key=lambda a: np.abs(diff[:, _IDX[a]]).mean())
    k = _IDX[angle]
    rest = np.median(ref.angles[:, k])
    peak = int(np.argmax(np.abs(ref.angles[:, k] - rest)))
    near = np.abs(ref_idx - peak) <= max(1, ref.length // 10)
    sel = near if near.any() else slice(None)
    ref_ext = ref.angles[peak, k] - rest
    user_ext = float(np.mean(user[sel, k])) - rest
    short = abs(user_ext) < abs(ref_ext) or np.sign(user_ext) != np.sign(ref_ext)
    base = angle.rsplit("_", 1)[0] if angle.endswith(("_left", "_right")) else angle
    words = _HINTS[base][0 if short else 1]
    return f"{worst}: {words}"


def score_repetitions(ref: Reference, times: np.ndarray, angles: np.ndarray) -> list[RepScore]:
    """Score every repetition of a performance (angles at the reference's rate, ``times (N,)``)."""
    idx, rep = align_offline(ref, angles)
    out = []
    key = ref.weights > 0.5 * ref.weights.max()
    ref_range = np.ptp(ref.angles[:, key], axis=0)
    for r in np.unique(rep):
        sel = rep == r
        covered = idx[sel]
        user = angles[sel]
        # A repetition counts when it went through most of the reference, took a plausible time
        # (0.4–2.5 times the reference's) and moved the exercised joints at least 30 % as far.
        duration = sel.sum() / ref.length
        moved = np.ptp(user[:, key], axis=0) >= 0.3 * ref_range
        if np.ptp(covered) < 0.6 * (ref.length - 1) or sel.sum() < 3 or not 0.4 <= duration <= 2.5 \
                or not moved.all():
            continue
        parts, devs, overall = part_scores(ref, user, covered)
        rom = {a: (float(user[:, i].min()), float(user[:, i].max())) for a, i in _IDX.items()}
        out.append(RepScore(float(times[sel][0]), float(times[sel][-1]), overall, parts, devs, rom,
                            hint_for(ref, user, covered, parts)))
    return out


def session_summary(ref: Reference, reps: list[RepScore]) -> dict:
    """The JSON of ``score`` (SPEC §14): overall, repetitions, parts with hints."""
    if not reps:
        return {"reference": ref.name, "overall": 0.0, "repetitions": [], "parts": {},
                "hint": "no repetition of the exercise was found"}
    part_names = list(PARTS)
    parts = {}
    for p in part_names:
        scores = [r.parts[p] for r in reps]
        parts[p] = {"score": float(np.mean(scores)), "deviation_deg": float(np.mean([r.deviation_deg[p] for r in reps])),
                    "weight": ref.part_weights()[p]}
    worst_rep = min(reps, key=lambda r: r.score)
    for p in part_names:
        parts[p]["hint"] = worst_rep.hint if worst_rep.hint.startswith(p + ":") else ""
    overall = float(np.mean([r.score for r in reps]))
    return {
        "reference": ref.name, "overall": overall,
        "spread": float(np.std([r.score for r in reps])),
        "hint": worst_rep.hint,
        "repetitions": [{"score": r.score, "start": r.start, "end": r.end, "parts": r.parts,
                         "deviation_deg": r.deviation_deg, "hint": r.hint,
                         "rom": {k: list(v) for k, v in r.rom.items()}} for r in reps],
        "parts": parts,
    }


class OnlineCoach:
    """Live coaching of one performer: push frames, read the repetition count, last score and hint."""

    def __init__(self, ref: Reference):
        self.ref = ref
        self.aligner = CyclicAligner(ref)
        self._wraps = 0
        self._next_t: float | None = None
        self._t: list[float] = []
        self._a: list[np.ndarray] = []
        self._idx: list[int] = []
        self._rep: list[int] = []
        self.last: RepScore | None = None
        self.phase = 0.0
        self.part_deviation: dict[str, float] = {}

    @property
    def repetitions(self) -> int:
        """Repetitions completed so far (the current one counts once it is 80 % through)."""
        return 0 if self.aligner.cost is None else self.aligner.completed()

    def push(self, t: float, positions: np.ndarray) -> int:
        """Add one frame (``positions (25, 3)`` world); returns the repetitions completed so far."""
        if self._next_t is not None and t < self._next_t:
            return self.repetitions
        self._next_t = t + 1.0 / self.ref.fps
        ang = joint_angles(np.asarray(positions, float))
        if not np.isfinite(ang).all():
            ang = np.where(np.isfinite(ang), ang, self._a[-1] if self._a else 0.0)
        self._t.append(t)
        self._a.append(ang)
        j, wraps = self.aligner.step(ang)
        self._idx.append(j)
        self._rep.append(wraps)
        self.phase = j / max(self.ref.length - 1, 1)
        if wraps > self._wraps:
            self._close_repetition(wraps - 1)
            self._wraps = wraps
        d = np.abs(ang - self.ref.angles[j])
        self.part_deviation = {p: float(max(d[_IDX[a]] for a in names)) for p, names in PARTS.items()}
        return self.repetitions

    def _close_repetition(self, rep: int) -> None:
        rep_arr = np.array(self._rep)
        # The online path's repetition labels are provisional; score the stretch between wraps.
        sel = np.nonzero(rep_arr == rep)[0]
        if len(sel) < 3:
            return
        user = np.stack(self._a)[sel]
        idx = np.array(self._idx)[sel]
        parts, devs, overall = part_scores(self.ref, user, idx)
        rom = {a: (float(user[:, i].min()), float(user[:, i].max())) for a, i in _IDX.items()}
        self.last = RepScore(self._t[sel[0]], self._t[sel[-1]], overall, parts, devs, rom,
                             hint_for(self.ref, user, idx, parts))

    @property
    def hint(self) -> str:
        return self.last.hint if self.last else "follow the trainer"

    def series(self) -> tuple[np.ndarray, np.ndarray]:
        """``(times (N,), angles (N, 15))`` of every sample pushed so far (for reports)."""
        if not self._t:
            return np.zeros(0), np.zeros((0, len(ANGLES)))
        return np.array(self._t), np.stack(self._a)
