"""Teaching an action: a labelled take joins the user's manifest, and a model is retrained from it.

The manifest is the same interchange as ``classify train`` (docs/FORMATS.md#labelled-take-manifests).
"""

from __future__ import annotations

import json
from pathlib import Path

from ...core.actions import ActionModel, WindowConfig, train
from ...errors import ConfigError, ModelError
from ...io.manifest import build_dataset, read_manifest
from .model import BUNDLED_MANIFEST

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


def train_model(manifest: Path, out: Path, *, include_bundled: bool = True,
                config: WindowConfig = WindowConfig()) -> ActionModel:
    """Train from the user's manifest (plus the bundled one when asked and present) and save it to ``out``."""
    entries = read_manifest(manifest)
    if include_bundled and BUNDLED_MANIFEST.is_file():
        entries = entries + read_manifest(BUNDLED_MANIFEST)
    ds = build_dataset(entries, config)
    if len(set(ds.labels.tolist())) < 2:
        raise ModelError(f"{manifest}: training needs at least two different actions; record another label "
                         "or include the bundled samples")
    model = train(ds.features, ds.labels, config=config,
                  meta={"trained_from": str(manifest), "bundled": bool(include_bundled)})
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    return model


__all__ = ["TEACH_MANIFEST", "check_label", "teach_entry", "train_model"]
