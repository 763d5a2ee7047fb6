"""Coach mode on real clinical movements: UI-PRMD correct against incorrect repetitions.

The protocol (the same for the coach and the baseline): for each movement
m02–m10 and subject, the reference is that subject's correct episode e01;
the correct episodes e02–e10 and the incorrect e01–e10 are scored against it.
The coach's constants were chosen on subjects s01–s05 (``TUNING``); the
figures reported are those of s06–s10 (``REPORTED``).

* **Coach**: ``score`` as the command line runs it (``coach_report.score_arrays``
  on the take read by ``io.read_take``, the reference made from e01 whole);
  a repetition's mark is the session's ``overall``.
* **Plain DTW baseline** (as the data's README defines it): the 19 measured
  joints relative to the SpineBase in Kinect camera space, the frame cost the
  mean joint distance, symmetric DTW (steps (1,0), (0,1), (1,1)), distance =
  the path's summed cost / (N + M); the mark is minus that distance.
* **Hints**: on movements whose incorrect form is one limb doing the wrong thing
  (``HINT_CHECKS``), the part the coach names first for each incorrect episode
  is compared with the part whose pose joints differ most from the correct
  episodes of that subject (``Subject.part_differing_most``); the share that
  agree, and the share naming a part of the limb the movement exercises (the
  side the subject's correct e01 moves: ``exercised_parts``).

* **Coach + model** (with ``--coach-model``): the coach with a learned model of correct
  variation (``core.coach_model``) trained on other subjects by ``train``
  (``python -m kinect_retarget coach-model train``); ``cross_validate`` is how it
  was chosen, on splits of s01–s05 alone.

The command for one movement: ``python -m kinect_retarget.evaluation.coach_uiprmd
--movements 7`` (``--subjects 1-5`` for the tuning half).

UI-PRMD is research-use data: it is read from ``../shared/data/ui_prmd`` and
nothing of it (nor anything learned from it) is stored in the project.
"""

from __future__ import annotations

import argparse
import json
from itertools import combinations
from pathlib import Path

import numpy as np

from .. import coach_report
from ..core import coach, coach_model
from ..core.skeleton import J
from ..io import read_take
from ..io.manifest import world_arrays
from .coach_eval import auc

MOVEMENTS = {2: "hurdle step", 3: "inline lunge", 4: "side lunge", 5: "sit to stand", 6: "active straight leg raise",
             7: "shoulder abduction", 8: "shoulder extension", 9: "shoulder internal-external rotation",
             10: "shoulder scaption"}
TUNING = tuple(range(1, 6))
REPORTED = tuple(range(6, 11))
CORRECT_EPISODES = tuple(range(2, 11))
INCORRECT_EPISODES = tuple(range(1, 11))
BASELINE_JOINTS = ("SpineBase", "SpineMid", "SpineShoulder", "Neck", "Head", "ShoulderLeft", "ElbowLeft",
                   "WristLeft", "ShoulderRight", "ElbowRight", "WristRight", "HipLeft", "KneeLeft", "AnkleLeft",
                   "FootLeft", "HipRight", "KneeRight", "AnkleRight", "FootRight")
# Movements whose incorrect form is one limb moving wrongly: the limb (leg or arm) and its parts. Most
# subjects exercise the right side, but s07 and s10 raise the left leg and the left arm (in the sensor's
# labels), so the side is the one whose limb moves more in the subject's correct e01 (``exercised_parts``).
HINT_CHECKS = {6: "leg", 7: "arm", 10: "arm"}
_LIMB = {"leg": ("AnkleLeft", "AnkleRight", ("hip", "knee")), "arm": ("WristLeft", "WristRight", ("shoulder", "elbow"))}


def exercised_parts(ref: coach.Reference, limb: str) -> tuple[str, str]:
    """The coach parts of the exercised ``limb`` ("leg" / "arm"): the side whose end moves more in ``ref``."""
    left, right, parts = _LIMB[limb]
    motion = dict(zip(coach.POSE_JOINTS, ref.pose_motion))
    side = "left" if motion[left] > motion[right] else "right"
    return tuple(f"{side} {p}" for p in parts)


def episode_path(root: Path, movement: int, subject: int, episode: int, incorrect: bool) -> Path:
    inc = "_inc" if incorrect else ""
    return root / f"kinect_pos{inc}" / f"m{movement:02d}_s{subject:02d}_e{episode:02d}_positions{inc}.txt.gz"


def _baseline_joints(take) -> np.ndarray:
    _, cam, _ = take.arrays()
    idx = [J[n] for n in BASELINE_JOINTS]
    return cam[:, idx] - cam[:, [J["SpineBase"]]]


def exercise_name(movement: int) -> str:
    """A movement's name in a coach model (``m04``); the references here are named ``m04_s06_e01``."""
    return f"m{movement:02d}"


def _reference(take, movement: int, subject: int) -> coach.Reference:
    t, p, s = world_arrays(take)
    return coach.make_reference(f"{exercise_name(movement)}_s{subject:02d}_e01", t, p, states=s,
                                swaps=coach_report.sensor_flags(take)["swaps"])


def whole_pose(take, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """``(pose (N, 18, 3), pose confidence (N, 18))`` of a whole take, as ``score`` computes them."""
    t, p, s = world_arrays(take)
    series = coach.angle_series(t, p, s, fps, with_pose=True, **coach_report.sensor_flags(take))
    return series[3], series[4]


class Subject:
    """One subject's episodes of one movement, read once: the reference and every scored take."""

    def __init__(self, root: Path, movement: int, subject: int, *, correct_only: bool = False):
        self.movement, self.subject = movement, subject
        self.takes = {}
        scored = ((False, (1,) + CORRECT_EPISODES),) + (() if correct_only else ((True, INCORRECT_EPISODES),))
        for incorrect, episodes in scored:
            for e in episodes:
                self.takes[(incorrect, e)] = read_take(episode_path(root, movement, subject, e, incorrect))
        self.ref = _reference(self.takes[(False, 1)], movement, subject)

    def scored(self):
        """``(incorrect, episode, take)`` of every scored episode."""
        for (incorrect, e), take in self.takes.items():
            if incorrect or e != 1:
                yield incorrect, e, take

    def coach_summary(self, take, model: coach_model.CoachModel | None = None) -> dict:
        t, p, s = world_arrays(take)
        exercise = None if model is None else model.select(exercise_name(self.movement), self.ref.name)
        summary, _, _ = coach_report.score_arrays(self.ref, t, p, s, model=exercise,
                                                  **coach_report.sensor_flags(take))
        return summary

    def baseline(self, take) -> float:
        ref = _baseline_joints(self.takes[(False, 1)])
        user = _baseline_joints(take)
        return -coach.dtw(np.linalg.norm(user[:, None] - ref[None], axis=-1).mean(-1))[0]

    def _pose(self, take) -> np.ndarray:
        t, p, s = world_arrays(take)
        return coach.angle_series(t, p, s, self.ref.fps, with_pose=True, **coach_report.sensor_flags(take))[3]

    @staticmethod
    def _aligned_distance(user: np.ndarray, other: np.ndarray) -> np.ndarray:
        """``(18,)`` each pose joint's mean distance (m) between two poses aligned by DTW."""
        _, path = coach.dtw(np.linalg.norm(user[:, None] - other[None], axis=-1).mean(-1))
        return np.linalg.norm(user[path[:, 0]] - other[path[:, 1]], axis=-1).mean(0)

    def part_differing_most(self, take) -> str:
        """The part that differs most from this subject's correct episodes, against how much they differ.

        Per pose joint: its mean aligned distance to the ten correct episodes,
        over (1 cm + the correct e02–e10's own mean distance to e01); a part
        takes its joints' largest.
        """
        if not hasattr(self, "_correct_poses"):
            self._correct_poses = [self._pose(self.takes[(False, e)]) for e in (1,) + CORRECT_EPISODES]
            first = self._correct_poses[0]
            self._spread = np.mean([self._aligned_distance(p, first) for p in self._correct_poses[1:]], axis=0)
        user = self._pose(take)
        far = np.mean([self._aligned_distance(user, other) for other in self._correct_poses], axis=0)
        ratio = far / (0.01 + self._spread)
        by_part = {part: max(ratio[coach.POSE_JOINTS.index(n)] for n in names)
                   for part, names in coach.POSE_PARTS.items()}
        return max(by_part, key=by_part.get)


def hint_part(summary: dict) -> str | None:
    """The part the coach names first (its worst repetition's hint), or None when it names none."""
    hint = summary.get("hint", "")
    part = hint.split(":", 1)[0]
    return part if part in coach.PARTS else None


def run(root: str | Path, subjects=REPORTED, *, movements=tuple(MOVEMENTS), hints: bool = True,
        model: coach_model.CoachModel | None = None, progress=lambda line: None) -> dict:
    """Per movement: AUCs of coach and baseline, the marks, and hint agreement; plus the pooled coach AUC.

    With ``model`` (a coach model trained on other subjects, ``train``), the coach's marks are those
    ``score --coach-model`` gives, and the result also holds ``model_auc`` and the model's means per movement
    and ``pooled_model_auc``; the coach's own columns are unchanged.
    """
    root = Path(root)
    out = {"subjects": list(subjects), "movements": {}}
    pooled_pos, pooled_neg = [], []
    pooled_model = {False: [], True: []}
    for m in movements:
        coach_marks = {False: [], True: []}
        base_marks = {False: [], True: []}
        model_marks = {False: [], True: []}
        agree = limb = checked = 0
        for s in subjects:
            subj = Subject(root, m, s)
            for incorrect, e, take in subj.scored():
                summary = subj.coach_summary(take)
                if model is not None:
                    model_marks[incorrect].append(subj.coach_summary(take, model)["overall"])
                coach_marks[incorrect].append(summary["overall"])
                base_marks[incorrect].append(subj.baseline(take))
                if hints and incorrect and m in HINT_CHECKS:
                    named = hint_part(summary)
                    checked += 1
                    agree += named == subj.part_differing_most(take)
                    limb += named in exercised_parts(subj.ref, HINT_CHECKS[m])
            progress(f"coach_uiprmd: m{m:02d} s{s:02d} done")
        pooled_pos += coach_marks[False]
        pooled_neg += coach_marks[True]
        row = {"name": MOVEMENTS[m],
               "coach_auc": auc(coach_marks[False], coach_marks[True]),
               "baseline_auc": auc(base_marks[False], base_marks[True]),
               "coach_correct_mean": float(np.mean(coach_marks[False])),
               "coach_incorrect_mean": float(np.mean(coach_marks[True]))}
        if checked:
            row.update(hint_checked=checked, hint_agrees_with_most_different=agree / checked,
                       hint_names_expected_limb=limb / checked)
        if model is not None:
            row.update(model_auc=auc(model_marks[False], model_marks[True]),
                       model_correct_mean=float(np.mean(model_marks[False])),
                       model_incorrect_mean=float(np.mean(model_marks[True])))
            for k in model_marks:
                pooled_model[k] += model_marks[k]
        out["movements"][f"m{m:02d}"] = row
    out["pooled_coach_auc"] = auc(pooled_pos, pooled_neg)
    if model is not None:
        out["pooled_model_auc"] = auc(pooled_model[False], pooled_model[True])
    return out


def train(root: str | Path, subjects=TUNING, *, movements=tuple(MOVEMENTS),
          progress=lambda line: None) -> coach_model.CoachModel:
    """A coach model of every movement from ``subjects``' correct e02–e10, each against the subject's own e01."""
    root = Path(root)
    exercises = {}
    for m in movements:
        examples = []
        for s in subjects:
            subj = Subject(root, m, s, correct_only=True)
            for _incorrect, _e, take in subj.scored():
                examples.append((subj.ref,) + whole_pose(take, subj.ref.fps))
            progress(f"coach-model: m{m:02d} s{s:02d} read")
        exercises[exercise_name(m)] = coach_model.fit_exercise(exercise_name(m), examples)
    return coach_model.CoachModel(exercises)


def cross_validate(root: str | Path, subjects=TUNING, *, movements=tuple(MOVEMENTS), held_out: int = 1,
                   progress=lambda line: None) -> dict:
    """The model chosen by splits of ``subjects`` alone: train on all but ``held_out`` of them, score those.

    Per split, each movement's model is trained on the other subjects' correct episodes; the held-out
    subjects' correct and incorrect episodes are scored whole (as ``score`` scores these one-repetition
    takes) without and with it. Per movement the mean over splits of the AUC, and the mean pooled AUC.
    With ``held_out`` = 1 (leave one subject out) a movement's AUC ranks one person's repetitions; with 2
    it also sees how two people's scores mix under one threshold.
    """
    root = Path(root)
    episodes = {}  # (movement, subject) -> (reference, [(incorrect, pose, confidence)])
    for m in movements:
        for s in subjects:
            subj = Subject(root, m, s)
            episodes[(m, s)] = (subj.ref, [(inc, *whole_pose(take, subj.ref.fps)) for inc, _e, take in subj.scored()])
            progress(f"coach-model cv: m{m:02d} s{s:02d} read")
    per = {m: {"shipped": [], "model": []} for m in movements}
    pooled = {"shipped": [], "model": []}
    splits = list(combinations(subjects, held_out))
    for held in splits:
        marks = {k: {False: [], True: []} for k in pooled}
        for m in movements:
            examples = [(episodes[(m, s)][0], pose, conf) for s in subjects if s not in held
                        for inc, pose, conf in episodes[(m, s)][1] if not inc]
            model = coach_model.fit_exercise(exercise_name(m), examples)
            mine = {k: {False: [], True: []} for k in pooled}
            for s in held:
                ref, scored = episodes[(m, s)]
                for inc, pose, conf in scored:
                    mine["shipped"][inc].append(-coach.pose_deviation(ref, pose, conf).value)
                    mine["model"][inc].append(-model.deviation(ref, pose, conf).value)
            for k in pooled:
                per[m][k].append(auc(mine[k][False], mine[k][True]))
                for inc in (False, True):
                    marks[k][inc] += mine[k][inc]
        for k in pooled:
            pooled[k].append(auc(marks[k][False], marks[k][True]))
    return {"subjects": list(subjects), "held_out": held_out, "splits": len(splits),
            "movements": {exercise_name(m): {k: float(np.mean(v)) for k, v in per[m].items()} for m in movements},
            "pooled": {k: float(np.mean(v)) for k, v in pooled.items()}}


def cv_table(result: dict) -> str:
    """One line per scorer: the mean AUC of each movement over the splits, and the mean pooled AUC."""
    held = result["held_out"]
    lines = [f"subjects {result['subjects']}: {result['splits']} splits, {held} held out "
             f"({'leave one subject out' if held == 1 else 'the model scores people it was not trained on'})"]
    for k in ("shipped", "model"):
        cells = " ".join(f"{m} {r[k]:.3f}" for m, r in result["movements"].items())
        lines.append(f"{k:8s} {cells} pooled {result['pooled'][k]:.3f}")
    return "\n".join(lines)


def table(result: dict) -> str:
    """The Markdown table of docs/EVALUATION.md §7 (UI-PRMD); with a model's columns when ``run`` had one."""
    subjects = result["subjects"]
    with_model = "pooled_model_auc" in result
    extra = " coach + model AUC | coach + model: correct / incorrect mean |" if with_model else ""
    lines = [f"UI-PRMD, subjects s{subjects[0]:02d}-s{subjects[-1]:02d}: correct e02-e10 and incorrect e01-e10 "
             "against the subject's correct e01", "",
             "| movement | | plain DTW AUC | coach AUC | coach: correct / incorrect mean |" + extra
             + " hint = part differing most | hint on the exercised limb |",
             "|---|---|---|---|---|" + "---|---|" * with_model + "---|---|"]
    for key, r in result["movements"].items():
        agree = f"{r['hint_agrees_with_most_different']:.0%} of {r['hint_checked']}" if "hint_checked" in r else "—"
        limb = f"{r['hint_names_expected_limb']:.0%}" if "hint_checked" in r else "—"
        model = (f" {r['model_auc']:.3f} | {r['model_correct_mean']:.1f} / {r['model_incorrect_mean']:.1f} |"
                 if with_model else "")
        lines.append(f"| {key} | {r['name']} | {r['baseline_auc']:.3f} | {r['coach_auc']:.3f} | "
                     f"{r['coach_correct_mean']:.1f} / {r['coach_incorrect_mean']:.1f} |{model} {agree} | {limb} |")
    lines += ["", f"Pooled over the nine movements (one threshold on `overall`): coach AUC "
                  f"{result['pooled_coach_auc']:.3f}"
              + (f", coach + model {result['pooled_model_auc']:.3f}." if with_model else ".")]
    return "\n".join(lines)


def numbers(text: str) -> tuple[int, ...]:
    """``"6-10"`` or ``"2,7"`` → the numbers."""
    out = []
    for piece in text.split(","):
        lo, _, hi = piece.partition("-")
        out += range(int(lo), int(hi or lo) + 1)
    return tuple(out)


def main(argv=None) -> int:

    parser = argparse.ArgumentParser(prog="python -m kinect_retarget.evaluation.coach_uiprmd",
                                     description="coach against plain DTW on UI-PRMD correct vs incorrect")
    parser.add_argument("--root", default="../shared/data/ui_prmd")
    parser.add_argument("--subjects", default="6-10", help="e.g. 6-10 (reported) or 1-5 (tuning)")
    parser.add_argument("--movements", default="2-10")
    parser.add_argument("--no-hints", action="store_true")
    parser.add_argument("--json", help="also write the result here")
    parser.add_argument("--coach-model", type=Path, metavar="MODEL.npz",
                        help="also score with this coach model (python -m kinect_retarget coach-model train)")
    args = parser.parse_args(argv)
    model = None if args.coach_model is None else coach_model.CoachModel.load(args.coach_model)
    result = run(args.root, numbers(args.subjects), movements=numbers(args.movements), hints=not args.no_hints,
                 model=model, progress=lambda line: print(line, flush=True))
    print(table(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
