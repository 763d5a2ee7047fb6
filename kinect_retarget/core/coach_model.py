"""A learned model of how correct repetitions of an exercise vary: an optional, calibrated overall score.

The shipped coach scores a repetition's pose against one reference
repetition, over a normaliser that only the reference gives (``coach.pose_deviation``).
How far one person's correct repetitions stray from their own reference
differs from person to person, so with one threshold for everybody one
person's correct repetitions can score among another's incorrect ones. A
*coach model* is learned from other people's correct repetitions of the same
exercise, each scored against that person's own reference:

* ``sigma (PHASES, 18)``: along the reference (``PHASES`` points in its time),
  how far each pose joint of a correct repetition strays from where the
  reference has it (the mean displacement along the DTW path, over the
  reference's normaliser), averaged over the training repetitions, the left
  and right twins averaged (so which side a person exercises does not matter),
  plus ``SIGMA_FLOOR`` × its mean;
* ``value_scale``: the median ``pose_deviation`` value of those repetitions;
* ``spread_scale``: the median of their displacement against ``sigma``.

A repetition's deviation with the model is ``(1 − MIX)·value / value_scale +
MIX·spread / spread_scale`` (1 for the training set's median correct
repetition, whatever the exercise), and its overall score is
``100·exp(−deviation·ln(100 / MEDIAN_SCORE))``: the median correct repetition of
the training people scores ``MEDIAN_SCORE``, on every exercise alike, so one
threshold on ``overall`` serves all of them. Only correct repetitions are
needed to train it. Parts, hints, repetition counts and the online coach do
not use it. How it was chosen and what it does on UI-PRMD: docs/EVALUATION.md §7.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ModelError
from . import coach
from .skeleton import CANONICAL, MIRROR, J

MODEL_FORMAT = "kinect_retarget.coach_model"
MODEL_VERSION = 1
PHASES = 20
"""Points along the reference's time at which a joint's displacement is compared with ``sigma``."""
SIGMA_FLOOR = 0.5
"""``sigma`` gets this share of its own mean added, so a joint that barely strays in training is not over-weighted."""
MIX = 0.5
"""The share of the displacement against ``sigma`` in the deviation; the rest is the shipped pose deviation."""
MEDIAN_SCORE = 90.0
"""The overall score of a repetition as far off as the training people's median correct one."""

_TWIN = np.array([coach.POSE_JOINTS.index(CANONICAL.joints[MIRROR[J[n]]]) for n in coach.POSE_JOINTS])
"""Each pose joint's left/right twin (itself on the midline)."""


def displacement(ref: coach.Reference, pose: np.ndarray, path: np.ndarray) -> np.ndarray:
    """``(PHASES, 18)`` each pose joint's distance from the reference's, in the reference's normaliser's units.

    ``pose (N, 18, 3)`` is turned onto the reference as ``pose_deviation`` does;
    ``path (K, 2)`` is its DTW path. Per reference frame, the joint's mean
    displacement (vector) over the user frames matched to it; its length is
    read at ``PHASES`` evenly spaced points of the reference's time and divided
    by ``coach.pose_normaliser``.
    """
    pose = coach._turned_onto(np.asarray(pose, float), ref.pose)
    diff = np.zeros(ref.pose.shape)
    count = np.zeros(ref.length)
    np.add.at(diff, path[:, 1], pose[path[:, 0]] - ref.pose[path[:, 1]])
    np.add.at(count, path[:, 1], 1.0)
    diff /= np.maximum(count, 1.0)[:, None, None]  # a DTW path visits every reference frame
    at = np.linspace(0.0, ref.length - 1, PHASES)
    lo = np.minimum(at.astype(int), ref.length - 2) if ref.length > 1 else np.zeros(PHASES, int)
    frac = (at - lo)[:, None, None]
    hi = np.minimum(lo + 1, ref.length - 1)
    sampled = diff[lo] * (1 - frac) + diff[hi] * frac
    return np.linalg.norm(sampled, axis=-1) / coach.pose_normaliser(ref)


@dataclass
class ExerciseModel:
    """One exercise's model of correct variation (see the module's docstring)."""

    name: str
    sigma: np.ndarray
    value_scale: float
    spread_scale: float

    def _spread(self, ref: coach.Reference, pose: np.ndarray, path: np.ndarray) -> float:
        return float((displacement(ref, pose, path) / self.sigma).mean()) * coach.timing_factor(ref, len(pose))

    def deviation(self, ref: coach.Reference, pose: np.ndarray,
                  confidence: np.ndarray | None = None) -> coach.PoseDeviation:
        """``coach.pose_deviation`` with ``value`` the model's: ``overall = 100·exp(−value)``."""
        dev = coach.pose_deviation(ref, pose, confidence)
        d = (1 - MIX) * dev.value / self.value_scale + MIX * self._spread(ref, pose, dev.path) / self.spread_scale
        return coach.PoseDeviation(float(d * np.log(100.0 / MEDIAN_SCORE)), dev.distance, dev.joints, dev.path)


def fit_exercise(name: str, examples) -> ExerciseModel:
    """Learn ``name``'s model from ``examples``: ``(reference, pose (N, 18, 3), confidence (N, 18) | None)``
    of correct repetitions, each with its own person's reference (a reference carrying a pose)."""
    examples = list(examples)
    if len(examples) < 2:
        raise ModelError(f"coach model {name!r}: needs at least two correct repetitions, got {len(examples)}")
    devs = [coach.pose_deviation(ref, pose, conf) for ref, pose, conf in examples]
    sigma = np.mean([displacement(ref, pose, d.path) for (ref, pose, _), d in zip(examples, devs)], axis=0)
    sigma = 0.5 * (sigma + sigma[:, _TWIN])
    sigma = sigma + SIGMA_FLOOR * sigma.mean() + 1e-9
    model = ExerciseModel(name, sigma, float(np.median([d.value for d in devs])), 1.0)
    model.spread_scale = float(np.median([model._spread(ref, pose, d.path)
                                          for (ref, pose, _), d in zip(examples, devs)]))
    return model


@dataclass
class CoachModel:
    """Models of several exercises, by name, in one file (``save`` / ``load``)."""

    exercises: dict[str, ExerciseModel]

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        names = list(self.exercises)
        arrays = {"format": np.array(MODEL_FORMAT), "version": np.array(MODEL_VERSION), "names": np.array(names),
                  "sigma": np.stack([self.exercises[n].sigma for n in names]),
                  "scales": np.array([[self.exercises[n].value_scale, self.exercises[n].spread_scale] for n in names])}
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path) -> "CoachModel":
        """Read a model written by ``save``; ``ModelError`` (one line) for anything else. Never unpickles."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except (ValueError, OSError, zipfile.BadZipFile, EOFError) as e:
            raise ModelError(f"{path}: not a coach model (.npz) file ({e})") from None
        if str(d.get("format", "")) != MODEL_FORMAT:
            raise ModelError(f"{path}: not a Kinect Retarget coach model")
        if int(d.get("version", -1)) != MODEL_VERSION:
            raise ModelError(f"{path}: coach model version {d.get('version')}; this add-on reads {MODEL_VERSION}")
        try:
            names, sigma, scales = [str(n) for n in d["names"]], d["sigma"], d["scales"]
        except KeyError as e:
            raise ModelError(f"{path}: coach model lacks {e}") from None
        if sigma.shape != (len(names), PHASES, len(coach.POSE_JOINTS)) or scales.shape != (len(names), 2) \
                or not len(names) or not (np.isfinite(sigma).all() and (sigma > 0).all()
                                          and np.isfinite(scales).all() and (scales > 0).all()):
            raise ModelError(f"{path}: malformed coach model (sigma {sigma.shape}, scales {scales.shape})")
        return cls({n: ExerciseModel(n, s, float(v), float(w)) for n, s, (v, w) in zip(names, sigma, scales)})

    def select(self, exercise: str | None, reference_name: str) -> ExerciseModel:
        """The model of ``exercise``; without one, the only model, or the one whose name starts the reference's."""
        if exercise is not None:
            if exercise not in self.exercises:
                raise ModelError(f"coach model has no exercise {exercise!r} (it has {', '.join(self.exercises)})")
            return self.exercises[exercise]
        if len(self.exercises) == 1:
            return next(iter(self.exercises.values()))
        matches = [n for n in self.exercises if reference_name.startswith(n)]
        if len(matches) != 1:
            raise ModelError(f"coach model holds {', '.join(self.exercises)}: say which with --exercise "
                             f"(the reference {reference_name!r} names {'none' if not matches else 'several'})")
        return self.exercises[matches[0]]
