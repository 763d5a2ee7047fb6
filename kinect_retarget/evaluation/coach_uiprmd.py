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

The command for one movement: ``python -m kinect_retarget.evaluation.coach_uiprmd
--movements 7`` (``--subjects 1-5`` for the tuning half).

UI-PRMD is research-use data: it is read from ``../shared/data/ui_prmd`` and
nothing of it (nor anything learned from it) is stored in the project.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .. import coach_report
from ..core import coach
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


class Subject:
    """One subject's episodes of one movement, read once: the reference and every scored take."""

    def __init__(self, root: Path, movement: int, subject: int):
        self.movement, self.subject = movement, subject
        self.takes = {}
        for incorrect, episodes in ((False, (1,) + CORRECT_EPISODES), (True, INCORRECT_EPISODES)):
            for e in episodes:
                self.takes[(incorrect, e)] = read_take(episode_path(root, movement, subject, e, incorrect))
        t, p, s = world_arrays(self.takes[(False, 1)])
        self.ref = coach.make_reference(f"m{movement:02d}_s{subject:02d}_e01", t, p, states=s,
                                        swaps=coach_report.sensor_flags(self.takes[(False, 1)])["swaps"])

    def scored(self):
        """``(incorrect, episode, take)`` of every scored episode."""
        for (incorrect, e), take in self.takes.items():
            if incorrect or e != 1:
                yield incorrect, e, take

    def coach_summary(self, take) -> dict:
        t, p, s = world_arrays(take)
        summary, _, _ = coach_report.score_arrays(self.ref, t, p, s, **coach_report.sensor_flags(take))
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
        progress=lambda line: None) -> dict:
    """Per movement: AUCs of coach and baseline, the marks, and hint agreement; plus the pooled coach AUC."""
    root = Path(root)
    out = {"subjects": list(subjects), "movements": {}}
    pooled_pos, pooled_neg = [], []
    for m in movements:
        coach_marks = {False: [], True: []}
        base_marks = {False: [], True: []}
        agree = limb = checked = 0
        for s in subjects:
            subj = Subject(root, m, s)
            for incorrect, e, take in subj.scored():
                summary = subj.coach_summary(take)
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
        out["movements"][f"m{m:02d}"] = row
    out["pooled_coach_auc"] = auc(pooled_pos, pooled_neg)
    return out


def table(result: dict) -> str:
    """The Markdown table of docs/EVALUATION.md §7 (UI-PRMD)."""
    subjects = result["subjects"]
    lines = [f"UI-PRMD, subjects s{subjects[0]:02d}-s{subjects[-1]:02d}: correct e02-e10 and incorrect e01-e10 "
             "against the subject's correct e01", "",
             "| movement | | plain DTW AUC | coach AUC | coach: correct / incorrect mean | hint = part differing most "
             "| hint on the exercised limb |", "|---|---|---|---|---|---|---|"]
    for key, r in result["movements"].items():
        agree = f"{r['hint_agrees_with_most_different']:.0%} of {r['hint_checked']}" if "hint_checked" in r else "—"
        limb = f"{r['hint_names_expected_limb']:.0%}" if "hint_checked" in r else "—"
        lines.append(f"| {key} | {r['name']} | {r['baseline_auc']:.3f} | {r['coach_auc']:.3f} | "
                     f"{r['coach_correct_mean']:.1f} / {r['coach_incorrect_mean']:.1f} | {agree} | {limb} |")
    lines += ["", f"Pooled over the nine movements (one threshold on `overall`): coach AUC "
                  f"{result['pooled_coach_auc']:.3f}."]
    return "\n".join(lines)


def _numbers(text: str) -> tuple[int, ...]:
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
    args = parser.parse_args(argv)
    result = run(args.root, _numbers(args.subjects), movements=_numbers(args.movements), hints=not args.no_hints,
                 progress=lambda line: print(line, flush=True))
    print(table(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
