"""``classify train|eval|cv|predict``: the action classifier from labelled takes (docs/DESIGN.md#action-classifier)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ..core import actions
from ..errors import ConfigError
from ..io import read_take
from ..io.manifest import build_dataset, read_manifest, select_subjects, world_arrays


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    t = sub.add_parser("train", help="train a model on a manifest of labelled takes")
    t.add_argument("--data", required=True, type=Path, help="manifest JSON (docs/DESIGN.md#action-classifier)")
    t.add_argument("--out", required=True, type=Path, help="model file (.npz)")
    _training_options(t)
    t.add_argument("--subjects", metavar="S1,S2", help="train only on the entries of these subjects")
    e = sub.add_parser("eval", help="accuracy, per-class recall and confusion of a model on a manifest")
    e.add_argument("--model", required=True, type=Path)
    e.add_argument("--data", required=True, type=Path)
    e.add_argument("--json", type=Path, help="write accuracy, recall, labels, confusion as JSON")
    e.add_argument("--no-reject", action="store_true", help="count every window, never 'none of these'")
    e.add_argument("--subjects", metavar="S1,S2", help="evaluate only the entries of these subjects")
    e.add_argument("--per", choices=("window", "entry"), default="window",
                   help="score every window (default) or one label per manifest entry (its windows' vote)")
    c = sub.add_parser("cv", help="cross-validation that never splits a take or source stretch")
    c.add_argument("--data", required=True, type=Path)
    c.add_argument("--by", choices=("group", "subject"), default="group",
                   help="what may not be on both sides: the source stretch (default) or the subject")
    c.add_argument("--folds", type=int, default=2)
    c.add_argument("--per", choices=("window", "entry"), default="window",
                   help="score every held-out window (default) or one label per manifest entry")
    c.add_argument("--subjects", metavar="S1,S2", help="cross-validate only the entries of these subjects")
    _training_options(c)
    c.add_argument("--json", type=Path)
    r = sub.add_parser("predict", help="label the stretches of a take")
    r.add_argument("--model", required=True, type=Path)
    r.add_argument("take", type=Path)
    r.add_argument("--body", type=int, default=0)
    r.add_argument("--json", type=Path)


def _training_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--window", type=float, default=actions.WindowConfig.length, help="window length, s")
    p.add_argument("--hop", type=float, default=actions.WindowConfig.hop, help="window step, s")
    p.add_argument("--C", type=float, default=10.0, help="SVM regularisation")
    p.add_argument("--gamma-factor", type=float, default=0.3,
                   help="RBF width: gamma = factor / features on standardised features (1 = scikit-learn 'scale')")
    p.add_argument("--augment", type=int, default=0, metavar="N",
                   help="N varied copies of every training window (time warp, trim, turn, tilt, size; mirror where "
                        "the manifest entry allows it)")
    p.add_argument("--bags", type=int, default=1, metavar="K",
                   help="train K SVMs, each on the real windows and its own draw of --augment copies, and keep "
                        "their average (one model of the same form; less variance from the random copies)")
    p.add_argument("--seed", type=int, default=0,
                   help="augmentation seed: with the file, it seeds each manifest entry's copies (default 0)")
    p.add_argument("--whole", action="store_true",
                   help="one window per manifest entry, its whole stretch (one label per file, e.g. MSR Action3D); "
                        "a model trained so is evaluated so")
    p.add_argument("--dtw-weight", type=float, default=0.0, metavar="W",
                   help="fuse a DTW nearest-neighbour model on the windows' joint-angle sequences into the SVM's "
                        "one-vs-one decisions with weight W (0: the SVM alone; docs/EVALUATION.md §6)")
    p.add_argument("--min-vote-share", type=float, default=0.6,
                   help="share of one-vs-one votes the winner needs, else 'none of these'")
    p.add_argument("--novelty-margin", type=float, default=actions.NOVELTY_MARGIN,
                   help="how much farther than its own class's spread a window may be before it is 'none of these'")


def _config(args) -> actions.WindowConfig:
    if args.window <= 0 or args.hop <= 0:
        raise ConfigError("--window and --hop must be positive seconds")
    if args.augment < 0:
        raise ConfigError("--augment must be 0 or more copies")
    if args.dtw_weight < 0:
        raise ConfigError("--dtw-weight must be 0 or more")
    if args.bags < 1 or (args.bags > 1 and args.augment < 1):
        raise ConfigError("--bags must be 1 or more, and more than 1 needs --augment copies to draw")
    return actions.WindowConfig(length=args.window, hop=args.hop)


def _train_kwargs(args) -> dict:
    return {"C": args.C, "gamma_factor": args.gamma_factor, "min_vote_share": args.min_vote_share,
            "novelty_margin": args.novelty_margin, "dtw_weight": args.dtw_weight}


def run(args: argparse.Namespace) -> int:
    return {"train": _train, "eval": _eval, "cv": _cv, "predict": _predict}[args.action](args)


def _dataset(path: Path, config: actions.WindowConfig, subjects: str | None = None, augment: int = 0,
             whole: bool = False, seed: int = 0, sequences: bool = False):
    return build_dataset(select_subjects(read_manifest(path), subjects), config, augment=augment, seed=seed,
                         whole=whole, sequences=sequences)


def _train(args) -> int:
    config = _config(args)
    t0 = time.perf_counter()
    ds = _dataset(args.data, config, args.subjects, args.augment * args.bags, args.whole, args.seed,
                  args.dtw_weight > 0)
    real = ~ds.augmented
    model = actions.train(ds.features, ds.labels, config=config, references=real, bags=ds.bags(args.bags),
                          sequences=ds.sequences,
                          **_train_kwargs(args),
                          meta={"manifest": str(args.data), "windows": int(real.sum()), "augment": args.augment,
                                "bags": args.bags, "seed": args.seed, "subjects": args.subjects,
                                "whole": bool(args.whole)})
    model.save(args.out)
    counts = {str(k): int(v) for k, v in zip(*np.unique(ds.labels[real], return_counts=True))}
    extra = f" (+{int(ds.augmented.sum())} augmented)" if args.augment else ""
    if args.bags > 1:
        extra += f", {args.bags} SVMs averaged ({len(model.support_vectors)} support vectors)"
    print(f"trained on {int(real.sum())} windows{extra} of {len(counts)} actions in "
          f"{time.perf_counter() - t0:.1f} s -> {args.out}")
    for k, v in counts.items():
        print(f"  {k:20s} {v:5d} windows")
    return 0


def report(true: np.ndarray, pred: list, labels: list[str], unit: str = "windows") -> dict:
    """Accuracy over every window or entry (a rejection counts as wrong), per-class recall and the confusion.

    ``confusion[i][j]`` counts items of ``labels[i]`` predicted as ``labels[j]``;
    the last column counts rejections ("none"). ``recall[label]`` is the share
    of that label's items predicted as it; ``accepted_accuracy`` the share of
    accepted items that are right.
    """
    index = {l: i for i, l in enumerate(labels)}
    conf = np.zeros((len(labels), len(labels) + 1), dtype=int)
    for t, p in zip(true, pred):
        conf[index[str(t)], index.get(p, len(labels)) if p is not None else len(labels)] += 1
    correct = int(sum(str(t) == p for t, p in zip(true, pred)))
    rejected = int(sum(p is None for p in pred))
    rows = conf.sum(1)
    recall = {l: (float(conf[i, i] / rows[i]) if rows[i] else None) for i, l in enumerate(labels)}
    accepted = len(true) - rejected
    return {"accuracy": correct / max(len(true), 1), "labels": labels, "columns": labels + ["none"],
            "confusion": conf.tolist(), "recall": recall, "unit": unit, "windows": int(len(true)),
            "rejected": rejected, "accepted_accuracy": correct / accepted if accepted else None}


def entry_predictions(model: actions.ActionModel, ds, *, reject: bool = True):
    """``(entry ids, true labels, predicted labels)``: one label per manifest entry, the vote of its windows."""
    real = ~ds.augmented
    seqs = ds.sequences[real] if model.fused and ds.sequences is not None else None
    pred, _, _ = model.predict(ds.features[real], reject=reject, sequences=seqs)
    ids, true, out = [], [], []
    for e in np.unique(ds.entries[real]):
        sel = ds.entries[real] == e
        ids.append(int(e))
        true.append(str(ds.labels[real][sel][0]))
        out.append(actions.vote([p for p, s in zip(pred, sel) if s]))
    return ids, np.array(true), out


def _print_report(rep: dict) -> None:
    print(f"accuracy {rep['accuracy'] * 100:.1f} % on {rep['windows']} {rep.get('unit', 'windows')} "
          f"({rep['rejected']} rejected)")
    width = max(len(l) for l in rep["columns"])
    print(" " * (width + 1) + " ".join(f"{c[:6]:>6s}" for c in rep["columns"]))
    for lab, row in zip(rep["labels"], rep["confusion"]):
        r = rep.get("recall", {}).get(lab)
        print(f"{lab:>{width}s} " + " ".join(f"{v:6d}" for v in row)
              + (f"   recall {r * 100:5.1f} %" if r is not None else ""))


def _write_json(path: Path | None, data: dict) -> None:
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=2))


def _eval(args) -> int:
    model = actions.ActionModel.load(args.model)
    ds = _dataset(args.data, model.config, args.subjects, whole=bool(model.meta.get("whole")),
                  sequences=model.fused)
    labels = sorted(set(map(str, model.classes)) | set(map(str, ds.labels)))
    if args.per == "entry":
        _ids, true, pred = entry_predictions(model, ds, reject=not args.no_reject)
        rep = report(true, pred, labels, unit="entries")
    else:
        pred, _, _ = model.predict(ds.features, reject=not args.no_reject, sequences=ds.sequences)
        rep = report(ds.labels, pred, labels)
    _print_report(rep)
    _write_json(args.json, rep)
    return 0


def fold_of(labels: np.ndarray, groups: np.ndarray, folds: int) -> np.ndarray:
    """Fold of every window; -1 for windows of a label that has a single group (train-only).

    Each label's groups are dealt round-robin to the folds, so every fold tests
    every label that has enough independent stretches.
    """
    out = np.full(len(labels), -1)
    for lab in np.unique(labels):
        gs = sorted(set(groups[labels == lab]))
        if len(gs) < 2:
            continue
        for k, g in enumerate(gs):
            out[(labels == lab) & (groups == g)] = k % folds
    return out


def subject_fold_of(labels: np.ndarray, subjects: np.ndarray, folds: int) -> np.ndarray:
    """Fold of every window by subject: every subject's windows in one fold for all labels (dealt in name order).

    Windows of a label that a single subject performed are train-only (-1).
    """
    order = {s: k % folds for k, s in enumerate(sorted(set(subjects)))}
    out = np.array([order[s] for s in subjects], dtype=int)
    for lab in np.unique(labels):
        sel = labels == lab
        if len(set(subjects[sel])) < 2:
            out[sel] = -1
    return out


def cross_validate(ds, *, by: str = "group", folds: int = 2, config=actions.WindowConfig(), per: str = "window",
                   bags: int = 1, **train_kwargs) -> dict:
    """Held-out predictions of ``folds`` models, never putting one group (or subject) on both sides.

    Augmented windows of the training side train; only real windows are tested.
    ``per="entry"`` scores one label per manifest entry (the vote of its windows).
    ``bags`` > 1 bags each model over that many draws of the copies (``Dataset.bags``).
    """
    if by == "group":
        fold = fold_of(ds.labels, ds.groups, folds)
    else:
        fold = subject_fold_of(ds.labels, ds.subjects, folds)
    true, pred = [], []
    for k in range(folds):
        test = fold == k
        if not test.any():
            continue
        train_part = ds.subset(~test)
        model = actions.train(train_part.features, train_part.labels, config=config,
                              references=~train_part.augmented, bags=train_part.bags(bags),
                              sequences=train_part.sequences, **train_kwargs)
        held = ds.subset(test & ~ds.augmented)
        if per == "entry":
            _ids, t, p = entry_predictions(model, held)
        else:
            t = held.labels
            p, _, _ = model.predict(held.features, sequences=held.sequences)
        true += list(t)
        pred += list(p)
    evaluable = sorted(set(ds.labels[fold >= 0]))
    rep = report(np.array(true), pred, evaluable, unit="entries" if per == "entry" else "windows")
    rep["train_only"] = sorted(set(map(str, ds.labels)) - set(evaluable))
    rep["split"] = by
    rep["folds"] = folds
    return rep


def _cv(args) -> int:
    if args.folds < 2:
        raise ConfigError("--folds must be at least 2")
    config = _config(args)
    ds = _dataset(args.data, config, args.subjects, args.augment * args.bags, args.whole, args.seed,
                  args.dtw_weight > 0)
    rep = cross_validate(ds, by=args.by, folds=args.folds, config=config, per=args.per, bags=args.bags,
                         **_train_kwargs(args))
    _print_report(rep)
    if rep["train_only"]:
        print("not evaluable (one independent take/stretch only, so never tested): " + ", ".join(rep["train_only"]))
    _write_json(args.json, rep)
    return 0


def _predict(args) -> int:
    model = actions.ActionModel.load(args.model)
    t, p, s = world_arrays(read_take(args.take), args.body)
    rec = actions.ActionRecognizer(model)
    segments: list[dict] = []
    for ti, pi, si in zip(t, p, s):
        label = rec.push(ti, pi, si)
        if segments and segments[-1]["label"] == label:
            segments[-1]["end"] = float(ti)
        else:
            segments.append({"label": label, "start": float(ti), "end": float(ti)})
    for seg in segments:
        print(f"{seg['start']:8.2f} {seg['end']:8.2f}  {seg['label'] or '(waiting)'}")
    _write_json(args.json, {"segments": segments})
    return 0
