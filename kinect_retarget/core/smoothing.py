"""Jitter smoothing of joint positions (docs/DESIGN.md#smoothing): Kinect SDK Holt double-exponential and One Euro.

Both filters run per anatomical joint, vectorised over joints, on one
performer's relabelled body (docs/DESIGN.md#the-chain: the relabel comes first, so a swapped
frame is never blended with an unswapped one). ``update(t, positions (J, 3)
metres, states (J,)) -> positions (J, 3)``. A joint that is not tracked (state
0) or NaN holds its last output and restarts its history when it comes back;
a joint never seen stays NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .quat import vector_norm
from .skeleton import INFERRED

# Kinect SDK smoothing parameter sets (TransformSmoothParameters):
# (smoothing, correction, prediction, jitter radius m, max deviation radius m).
HOLT_PRESETS = {
    "default": (0.5, 0.5, 0.5, 0.05, 0.04),
    "smooth": (0.7, 0.3, 1.0, 1.0, 1.0),
    "sample_v2": (0.25, 0.25, 0.25, 0.03, 0.05),
}


@dataclass(frozen=True)
class HoltParameters:
    """Holt double-exponential parameters as the Kinect SDK names them (radii in metres, the rest in [0, 1])."""

    smoothing: float = 0.5
    correction: float = 0.5
    prediction: float = 0.5
    jitter_radius: float = 0.05
    max_deviation_radius: float = 0.04

    def __post_init__(self):
        for name in ("smoothing", "correction"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"Holt {name} = {v}: must be in [0, 1]")
        if self.prediction < 0 or self.jitter_radius <= 0 or self.max_deviation_radius <= 0:
            raise ConfigError(
                f"Holt prediction {self.prediction}, jitter radius {self.jitter_radius}, max deviation "
                f"{self.max_deviation_radius}: need prediction >= 0 and radii > 0 (metres)")

    @classmethod
    def preset(cls, name: str) -> "HoltParameters":
        try:
            return cls(*HOLT_PRESETS[name])
        except KeyError:
            raise ConfigError(f"unknown Holt preset {name!r}; known: {', '.join(HOLT_PRESETS)}") from None


def _valid(positions: np.ndarray, states: np.ndarray | None) -> np.ndarray:
    ok = np.logical_and.reduce(np.isfinite(positions), axis=-1)  # .all(axis=-1) without its Python wrapper
    if states is not None:
        ok &= np.asarray(states) > 0
    return ok


def _check(positions, states) -> tuple[np.ndarray, np.ndarray | None]:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ConfigError(f"smoothing: expected positions (J, 3), got {p.shape}")
    if states is not None:
        states = np.asarray(states)
        if states.shape != p.shape[:1]:
            raise ConfigError(f"smoothing: expected states ({p.shape[0]},), got {states.shape}")
    return p, states


class HoltSmoother:
    """The Kinect SDK's joint filter: Holt double-exponential with a jitter radius and a deviation clamp.

    Behaviour as documented by Microsoft (Azimi, "Skeletal Joint Smoothing
    White Paper", Kinect for Windows SDK): the input first moves toward the
    last output when it lies within the jitter radius; the Holt level/trend
    update follows; the output is the level plus ``prediction`` times the
    trend, pulled back to within ``max_deviation_radius`` of the input.
    Inferred joints get both radii doubled, as in the SDK sample.
    """

    def __init__(self, params: HoltParameters | None = None, **overrides):
        if params is None:
            params = HoltParameters(**overrides) if overrides else HoltParameters()
        self.params = params
        self.reset()

    def reset(self) -> None:
        self._level = None  # (J, 3) filtered level
        self._trend = None
        self._raw = None  # previous raw input
        self._count = None  # (J,) frames since the joint (re)appeared
        self._out = None

    def update(self, t: float, positions, states=None) -> np.ndarray:
        p, states = _check(positions, states)
        n = len(p)
        if self._level is None or len(self._level) != n:
            self._level = np.full((n, 3), np.nan)
            self._trend = np.zeros((n, 3))
            self._raw = np.full((n, 3), np.nan)
            self._count = np.zeros(n, dtype=np.int64)
            self._out = np.full((n, 3), np.nan)
        pr = self.params
        ok = _valid(p, states)
        scale = np.ones(n)
        if states is not None:
            scale[np.asarray(states) == INFERRED] = 2.0
        jitter = pr.jitter_radius * scale
        max_dev = pr.max_deviation_radius * scale

        first = ok & (self._count == 0)
        second = ok & (self._count == 1)
        later = ok & (self._count >= 2)
        level = self._level.copy()
        trend = self._trend.copy()

        level[first] = p[first]
        trend[first] = 0.0

        mid = 0.5 * (p[second] + self._raw[second])
        trend[second] = (mid - self._level[second]) * pr.correction + self._trend[second] * (1.0 - pr.correction)
        level[second] = mid

        if later.any():
            prev = self._level[later]
            raw = p[later]
            dist = vector_norm(raw - prev)
            j = jitter[later]
            inside = dist <= j
            w = np.where(inside, dist / j, 1.0)[:, None]
            raw = raw * w + prev * (1.0 - w)
            new_level = raw * (1.0 - pr.smoothing) + (prev + self._trend[later]) * pr.smoothing
            trend[later] = (new_level - prev) * pr.correction + self._trend[later] * (1.0 - pr.correction)
            level[later] = new_level

        predicted = level + trend * pr.prediction
        dev = vector_norm(predicted - p)
        over = ok & (dev > max_dev)
        if over.any():
            k = (max_dev[over] / dev[over])[:, None]
            predicted[over] = predicted[over] * k + p[over] * (1.0 - k)

        self._level = np.where(ok[:, None], level, self._level)
        self._trend = np.where(ok[:, None], trend, self._trend)
        self._raw = np.where(ok[:, None], p, self._raw)
        self._count = np.where(ok, self._count + 1, 0)
        self._out = np.where(ok[:, None], predicted, self._out)
        return self._out.copy()


def _alpha(cutoff_hz: np.ndarray | float, dt: float) -> np.ndarray | float:
    if isinstance(cutoff_hz, (float, int)):  # one cutoff (per frame): Python floats, the same operations
        return 1.0 / (1.0 + (1.0 / (2.0 * math.pi * cutoff_hz)) / dt)
    tau = 1.0 / (2.0 * np.pi * np.asarray(cutoff_hz))
    return 1.0 / (1.0 + tau / dt)


class OneEuroSmoother:
    """The One Euro filter (Casiez, Roussel, Vogel, CHI 2012) per joint, on the 3-D position.

    ``min_cutoff`` Hz: the cut-off when the joint is still (lower = less
    jitter, more lag); ``beta`` 1/m (Hz of cut-off per m/s of speed): how
    fast the cut-off rises with the joint's speed, so motion is followed with
    little lag; ``d_cutoff`` Hz: the cut-off of the speed estimate. The
    defaults (1.5 Hz, 1.0 /m, 1.0 Hz) were chosen on the seven real Kinect v2
    Labanotation takes at 30 fps: jitter at most 0.42 of the raw's with at
    most one frame of lag on every take (docs/EVALUATION.md). Time steps come from ``t`` (seconds); a repeated or
    backwards ``t`` falls back to ``fallback_dt``.
    """

    def __init__(self, min_cutoff: float = 1.5, beta: float = 1.0, d_cutoff: float = 1.0, *,
                 fallback_dt: float = 1.0 / 30.0):
        if min_cutoff <= 0 or d_cutoff <= 0 or beta < 0 or fallback_dt <= 0:
            raise ConfigError(f"One Euro min_cutoff {min_cutoff} Hz, beta {beta}, d_cutoff {d_cutoff} Hz: "
                              "need cut-offs > 0 and beta >= 0")
        self.min_cutoff, self.beta, self.d_cutoff, self.fallback_dt = min_cutoff, beta, d_cutoff, fallback_dt
        self.reset()

    def reset(self) -> None:
        self._x = None
        self._dx = None
        self._seen = None
        self._t = None

    def update(self, t: float, positions, states=None) -> np.ndarray:
        p, states = _check(positions, states)
        n = len(p)
        if self._x is None or len(self._x) != n:
            self._x = np.full((n, 3), np.nan)
            self._dx = np.zeros((n, 3))
            self._seen = np.zeros(n, bool)
        dt = self.fallback_dt if self._t is None or not (t > self._t) else float(t - self._t)
        self._t = t
        ok = _valid(p, states)
        if np.count_nonzero(ok & self._seen) == n:  # every joint followed on: the steps below on whole arrays
            a_d = _alpha(self.d_cutoff, dt)
            dx = a_d * ((p - self._x) / dt) + (1.0 - a_d) * self._dx
            a = _alpha(self.min_cutoff + self.beta * vector_norm(dx), dt)[:, None]
            self._x = a * p + (1.0 - a) * self._x
            self._dx = dx
            return self._x.copy()  # finite: p and the history are
        fresh = ok & ~self._seen
        cont = ok & self._seen
        x = self._x.copy()
        dx = self._dx.copy()
        x[fresh] = p[fresh]
        dx[fresh] = 0.0
        if cont.any():
            raw_dx = (p[cont] - self._x[cont]) / dt
            a_d = _alpha(self.d_cutoff, dt)
            dx[cont] = a_d * raw_dx + (1.0 - a_d) * self._dx[cont]
            speed = vector_norm(dx[cont])
            a = _alpha(self.min_cutoff + self.beta * speed, dt)[:, None]
            x[cont] = a * p[cont] + (1.0 - a) * self._x[cont]
        self._x = np.where(ok[:, None], x, self._x)
        self._dx = np.where(ok[:, None], dx, self._dx)
        self._seen = ok  # an untracked frame restarts the joint's history
        held = np.isfinite(self._x).all(axis=1)
        out = self._x.copy()
        out[~held] = np.nan
        return out


class NoSmoother:
    """Pass-through with the same interface."""

    def reset(self) -> None:
        pass

    def update(self, t: float, positions, states=None) -> np.ndarray:
        p, _ = _check(positions, states)
        return p.copy()


SMOOTHERS = ("none", "holt", "one_euro")


def make_smoother(kind: str = "holt", **params):
    """A smoother by name: ``"holt"`` (``preset="default"|"smooth"|"sample_v2"`` or the five parameters),
    ``"one_euro"`` (``min_cutoff``, ``beta``, ``d_cutoff``) or ``"none"``.

    >>> make_smoother("holt", preset="smooth").params.smoothing
    0.7
    """
    if kind == "none":
        if params:
            raise ConfigError(f"smoother 'none' takes no parameters, got {', '.join(params)}")
        return NoSmoother()
    if kind == "holt":
        preset = params.pop("preset", None)
        try:
            base = HoltParameters.preset(preset) if preset is not None else HoltParameters()
            values = {**base.__dict__, **params}
            return HoltSmoother(HoltParameters(**values))
        except TypeError as e:
            raise ConfigError(f"Holt smoother: {e}") from None
    if kind == "one_euro":
        try:
            return OneEuroSmoother(**params)
        except TypeError as e:
            raise ConfigError(f"One Euro smoother: {e}") from None
    raise ConfigError(f"unknown smoother {kind!r}; use one of {', '.join(SMOOTHERS)}")


def smooth_track(smoother, times, positions, states=None) -> np.ndarray:
    """Run ``smoother`` over a whole track: ``positions (F, J, 3)`` -> ``(F, J, 3)``."""
    p = np.asarray(positions, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 3 or t.shape != (len(p),):
        raise ConfigError(f"smooth_track: expected times (F,) and positions (F, J, 3); got {t.shape}, {p.shape}")
    smoother.reset()
    out = np.empty_like(p)
    for i in range(len(p)):
        out[i] = smoother.update(t[i], p[i], None if states is None else states[i])
    return out


__all__ = [
    "HOLT_PRESETS", "HoltParameters", "HoltSmoother", "OneEuroSmoother", "NoSmoother", "SMOOTHERS",
    "make_smoother", "smooth_track",
]
