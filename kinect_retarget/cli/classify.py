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
from ..io.manifest import build_dataset, read_manifest, world_arrays


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    t = sub.add_parser("train", help="train a model on a manifest of labelled takes")
    t.add_argument("--data", required=True, type=Path, help="manifest JSON (docs/DESIGN.md#action-classifier)")
    t.add_argument("--out", required=True, type=Path, help="model file (.npz)")
    t.add_argument("--window", type=float, default=actions.WindowConfig.length, help="window length, s")
    t.add_argument("--hop", type=float, default=actions.WindowConfig.hop, help="window step, s")
    t.add_argument("--C", type=float, default=10.0, help="SVM regularisation")
    t.add_argument("--min-vote-share", type=float, default=0.6,
                   help="share of one-vs-one votes the winner needs, else 'none of these'")
    e = sub.add_parser("eval", help="accuracy and confusion of a model on a manifest")
    e.add_argument("--model", required=True, type=Path)
    e.add_argument("--data", required=True, type=Path)
    e.add_argument("--json", type=Path, help="write accuracy, labels, confusion as JSON")
    e.add_argument("--no-reject", action="store_true", help="count every window, never 'none of these'")
    c = sub.add_parser("cv", help="cross-validation that never splits a take or source stretch")
    c.add_argument("--data", required=True, type=Path)
    c.add_argument("--by", choices=("group", "subject"), default="group",
                   help="what may not be on both sides: the source stretch (default) or the subject")
    c.add_argument("--folds", type=int, default=2)
    c.add_argument("--json", type=Path)
    r = sub.add_parser("predict", help="label the stretches of a take")
    r.add_argument("--model", required=True, type=Path)
    r.add_argument("take", type=Path)
    r.add_argument("--body", type=int, default=0)
    r.add_argument("--json", type=Path)


def run(args: argparse.Namespace) -> int:
    return {"train": _train, "eval": _eval, "cv": _cv, "predict": _predict}[args.action](args)


def _dataset(path: Path, config: actions.WindowConfig):
    return build_dataset(read_manifest(path), config)


def _train(args) -> int:
    if args.window <= 0 or args.hop <= 0:
        raise ConfigError("--window and --hop must be positive seconds")
    config = actions.WindowConfig(length=args.window, hop=args.hop)
    t0 = time.perf_counter()
    ds = _dataset(args.data, config)
    model = actions.train(ds.features, ds.labels, config=config, C=args.C, min_vote_share=args.min_vote_share,
                          meta={"manifest": str(args.data), "windows": int(len(ds.labels))})
    model.save(args.out)
    counts = {str(k): int(v) for k, v in zip(*np.unique(ds.labels, return_counts=True))}
    print(f"trained on {len(ds.labels)} windows of {len(counts)} actions in {time.perf_counter() - t0:.1f} s "
          f"-> {args.out}")
    for k, v in counts.items():
        print(f"  {k:20s} {v:5d} windows")
    return 0


def report(true: np.ndarray, pred: list, labels: list[str]) -> dict:
    """Accuracy over every window (a rejected window counts as wrong) and the confusion matrix.

    ``confusion[i][j]`` counts windows of ``labels[i]`` predicted as ``labels[j]``;
    the last column counts rejections ("none").
    """
    index = {l: i for i, l in enumerate(labels)}
    conf = np.zeros((len(labels), len(labels) + 1), dtype=int)
    for t, p in zip(true, pred):
        conf[index[str(t)], index.get(p, len(labels)) if p is not None else len(labels)] += 1
    correct = int(sum(str(t) == p for t, p in zip(true, pred)))
    rejected = int(sum(p is None for p in pred))
    return {"accuracy": correct / max(len(true), 1), "labels": labels, "columns": labels + ["none"],
            "confusion": conf.tolist(), "windows": int(len(true)), "rejected": rejected}


def _print_report(rep: dict) -> None:
    print(f"accuracy {rep['accuracy'] * 100:.1f} % on {rep['windows']} windows ({rep['rejected']} rejected)")
    width = max(len(l) for l in rep["columns"])
    print(" " * (width + 1) + " ".join(f"{c[:6]:>6s}" for c in rep["columns"]))
    for lab, row in zip(rep["labels"], rep["confusion"]):
        print(f"{lab:>{width}s} " + " ".join(f"{v:6d}" for v in row))


def _write_json(path: Path | None, data: dict) -> None:
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=2))


def _eval(args) -> int:
    model = actions.ActionModel.load(args.model)
    ds = _dataset(args.data, model.config)
    pred, _, _ = model.predict(ds.features, reject=not args.no_reject)
    labels = sorted(set(map(str, model.classes)) | set(map(str, ds.labels)))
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


def cross_validate(ds, *, by: str = "group", folds: int = 2, config=actions.WindowConfig()) -> dict:
    keys = ds.groups if by == "group" else ds.subjects
    fold = fold_of(ds.labels, keys, folds)
    true, pred = [], []
    for k in range(folds):
        test = fold == k
        if not test.any():
            continue
        model = actions.train(ds.features[~test], ds.labels[~test], config=config)
        p, _, _ = model.predict(ds.features[test])
        true += list(ds.labels[test])
        pred += p
    evaluable = sorted(set(ds.labels[fold >= 0]))
    rep = report(np.array(true), pred, evaluable)
    rep["train_only"] = sorted(set(map(str, ds.labels)) - set(evaluable))
    rep["split"] = by
    return rep


def _cv(args) -> int:
    if args.folds < 2:
        raise ConfigError("--folds must be at least 2")
    config = actions.WindowConfig()
    ds = _dataset(args.data, config)
    rep = cross_validate(ds, by=args.by, folds=args.folds, config=config)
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
