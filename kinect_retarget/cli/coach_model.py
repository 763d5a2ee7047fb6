"""``coach-model train|cv``: a learned model of correct repetitions for ``score --coach-model``.

``train`` learns, per movement, how far correct repetitions of the subjects
given stray from their own reference (``core.coach_model``) and writes one
``.npz``. The data is UI-PRMD's layout (``kinect_pos/mMM_sSS_eEE_positions.txt.gz``
…; ``evaluation.coach_uiprmd``). UI-PRMD is research-use data: a model trained
on it is kept outside the project (``out/`` is not committed). ``cv`` prints
the splits of the training subjects the model was chosen on
(docs/EVALUATION.md §7).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..errors import ConfigError
from ..evaluation import coach_uiprmd


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    t = sub.add_parser("train", help="learn every movement's model from the subjects' correct repetitions")
    c = sub.add_parser("cv", help="AUC without and with the model over splits of the subjects (held out)")
    for q in (t, c):
        q.add_argument("--data", required=True, type=Path, help="the UI-PRMD folder (kinect_pos/, kinect_pos_inc/)")
        q.add_argument("--subjects", default="1-5", help="subjects to learn from (default 1-5, the tuning half)")
        q.add_argument("--movements", default="2-10", help="movements (default 2-10)")
    t.add_argument("--out", required=True, type=Path, help="model file (.npz)")
    c.add_argument("--held-out", type=int, default=1, help="subjects held out per split (default 1)")
    c.add_argument("--json", type=Path, help="also write the result here")


def run(args: argparse.Namespace) -> int:
    if not (args.data / "kinect_pos").is_dir():
        raise ConfigError(f"{args.data}: not a UI-PRMD folder (no kinect_pos/)")
    subjects, movements = coach_uiprmd.numbers(args.subjects), coach_uiprmd.numbers(args.movements)
    if args.action == "train":
        model = coach_uiprmd.train(args.data, subjects, movements=movements)
        model.save(args.out)
        print(f"coach model of {', '.join(model.exercises)} from subjects {args.subjects}: {args.out}")
        return 0
    if not 1 <= args.held_out < len(subjects):
        raise ConfigError(f"--held-out {args.held_out}: must be at least 1 and leave one of the {len(subjects)} "
                          "subjects to train on")
    result = coach_uiprmd.cross_validate(args.data, subjects, movements=movements, held_out=args.held_out)
    print(coach_uiprmd.cv_table(result))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))
    return 0
