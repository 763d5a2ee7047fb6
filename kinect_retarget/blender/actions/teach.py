"""Teaching an action: a labelled take joins the user's manifest, and a model is retrained from it.

The manifest is the same interchange as ``classify train`` (docs/FORMATS.md#labelled-take-manifests).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ...core.actions import ActionModel, WindowConfig, feature_names, train
from ...errors import ConfigError, ModelError
from ...io.manifest import build_dataset, read_manifest
from .model import BUNDLED_SAMPLES

TEACH_MANIFEST = "manifest.json"


def check_label(label: str) -> str:
    """``ConfigError`` unless ``label`` is a usable action name (letters, digits, ``_``, ``-``)."""
    if not label or not label.replace("_", "").replace("-", "").isalnum():
        raise ConfigError(f"action label {label!r}: use letters, digits, '_' or '-' (for example 'wave')")
    return label


def teach_entry(manifest: Path, take: Path, label: str, *, subject: str = "user", start: float | None = None,
                end: float | None = None) -> list[dict]:
    """Append ``{"file", "label", "subject"[, "start", "end"]}`` for ``take`` to the user's manifest (created)."""
    check_label(label)
    manifest = Path(manifest)
    entries = []
    if manifest.is_file():
        try:
            entries = json.loads(manifest.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise ConfigError(f"{manifest} is not a JSON manifest ({e}); fix or delete it") from None
        if not isinstance(entries, list):
            raise ConfigError(f"{manifest} is not a manifest list; fix or delete it")
    try:
        rel = Path(take).resolve().relative_to(manifest.parent.resolve()).as_posix()
    except ValueError:
        rel = str(Path(take).resolve())
    entry = {"file": rel, "label": label, "subject": subject}
    if start is not None:
        entry["start"] = float(start)
    if end is not None:
        entry["end"] = float(end)
    entries.append(entry)
    manifest.parent.mkdir(parents=True, exist_ok=True)
    tmp = manifest.with_name(manifest.name + ".part")
    tmp.write_text(json.dumps(entries, indent=1), encoding="utf-8")
    tmp.replace(manifest)
    return entries


def bundled_samples(config: WindowConfig = WindowConfig()) -> tuple[np.ndarray, np.ndarray]:
    """``(features, labels)`` of the bundled action samples; ``ConfigError`` when missing or made for another
    window configuration (they are features, not takes: tools/make_bundled_data.py)."""
    if not BUNDLED_SAMPLES.is_file():
        raise ConfigError(f"the bundled action samples {BUNDLED_SAMPLES} are not installed; reinstall the "
                          "extension or retrain without them")
    with np.load(BUNDLED_SAMPLES, allow_pickle=False) as z:
        made_for = [str(c) for c in z["config"]]
        if made_for != [f"{k}={v}" for k, v in asdict(config).items()]:
            raise ConfigError(f"the bundled action samples were made for windows {', '.join(made_for)}; "
                              "retrain without them for other windows")
        features = z["features"].astype(np.float64)
        if features.ndim != 2 or features.shape[1] != len(feature_names()):
            raise ConfigError(f"the bundled action samples have {features.shape[-1]} features, this version "
                              f"computes {len(feature_names())}; reinstall the extension or retrain without them")
        return features, z["labels"].astype(str)


def train_model(manifest: Path | None, out: Path, *, include_bundled: bool = True,
                config: WindowConfig = WindowConfig()) -> ActionModel:
    """Train from the user's manifest (``None``: no clips of the user's) plus, when asked, the bundled samples,
    and save the model to ``out``."""
    features, labels = [], []
    if manifest is not None:
        ds = build_dataset(read_manifest(manifest), config)
        features.append(ds.features)
        labels.append(ds.labels)
    if include_bundled:
        f, lab = bundled_samples(config)
        features.append(f)
        labels.append(lab)
    if not features:
        raise ModelError("nothing to train on: record a clip or include the bundled samples")
    features, labels = np.concatenate(features), np.concatenate(labels)
    if len(set(labels.tolist())) < 2:
        raise ModelError(f"{manifest}: training needs at least two different actions; record another label "
                         "or include the bundled samples")
    model = train(features, labels, config=config,
                  meta={"trained_from": str(manifest), "bundled": bool(include_bundled)})
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    return model


__all__ = ["TEACH_MANIFEST", "check_label", "teach_entry", "bundled_samples", "train_model"]
