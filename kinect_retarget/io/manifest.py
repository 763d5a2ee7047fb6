"""Labelled-take manifests (docs/DESIGN.md#action-classifier) for training and evaluating the action classifier.

A manifest is a JSON list; each entry names a take and a label::

    [{"file": "take.krec", "label": "wave", "start": 1.2, "end": 3.4, "subject": "s01"}, ...]

``file`` is relative to the manifest; ``start``/``end`` in seconds (optional:
the whole take); ``subject`` optional (subject-disjoint splits). Two optional
keys of our own: ``body`` (which body of a multi-body take, by order of first
appearance, default 0) and ``simulate`` — for a BVH file, the options of
``io.bvh.simulate_bvh`` (camera_yaw_deg, seed, …) plus ``speed`` (a
time scale: 1.25 plays the motion 25 % faster), so labelled Kinect-like data
can be made from optical mocap without committing the generated takes; and
``mirror`` (true: the action means the same done with the other side, so
training may add mirrored copies; default false).

Windows of one entry share a *group*: the take plus its source stretch. Splits
never put one group on both sides.
"""

from __future__ import annotations

import json
import math
import zlib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..core import actions
from ..core.coords import camera_pose_for
from ..core.skeleton import Take
from ..errors import ConfigError, FormatError
from . import read_take
from . import jsonsafe
from .bvh import simulate_bvh


@dataclass
class Entry:
    """One labelled stretch of a take."""

    file: Path
    label: str
    start: float | None = None
    end: float | None = None
    subject: str | None = None
    body: int = 0
    simulate: dict | None = None
    index: int = 0
    mirror: bool = False

    @property
    def group(self) -> str:
        """The source stretch: the same mocap stretch seen from two cameras is one group."""
        return f"{self.file.name}[{self.start}:{self.end}]"

    @property
    def seed_key(self) -> int:
        """A number of the entry's own (its file's name, stretch and simulator options) that seeds its
        augmented copies, so they do not depend on which other entries are read or where the data lives."""
        sim = json.dumps(self.simulate, sort_keys=True) if self.simulate else ""
        return zlib.crc32(f"{self.file.name}[{self.start}:{self.end}]{sim}".encode())

    @property
    def take_key(self) -> str:
        return str(self.file) + (json.dumps(self.simulate, sort_keys=True) if self.simulate else "")


def read_manifest(path: str | Path) -> list[Entry]:
    """Validated entries of a manifest; ``FormatError`` naming the entry for anything malformed."""
    path = Path(path)
    try:
        data = jsonsafe.loads(path.read_bytes())
    except FileNotFoundError:
        raise
    except jsonsafe.JSONRejected as e:  # invalid, too deeply nested or absurd numbers: never a RecursionError
        raise FormatError(f"not a JSON manifest ({e})", path=path) from None
    if not isinstance(data, list) or not data:
        raise FormatError("a manifest is a non-empty JSON list of {\"file\", \"label\", …} entries", path=path)
    entries = []
    for i, e in enumerate(data):
        where = f"entry {i}"
        if not isinstance(e, dict) or not isinstance(e.get("file"), str) or not isinstance(e.get("label"), str):
            raise FormatError(f"{where}: needs a 'file' and a 'label' string", path=path)
        start, end = e.get("start"), e.get("end")
        for name, v in (("start", start), ("end", end)):
            if v is not None and (not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0):
                raise FormatError(f"{where}: '{name}' must be seconds >= 0", path=path)
        if start is not None and end is not None and end <= start:
            raise FormatError(f"{where}: 'end' must come after 'start'", path=path)
        sim = e.get("simulate")
        if sim is not None and not isinstance(sim, dict):
            raise FormatError(f"{where}: 'simulate' must be an object of simulator options", path=path)
        body = e.get("body", 0)
        if not isinstance(body, int) or body < 0:
            raise FormatError(f"{where}: 'body' must be a body number >= 0", path=path)
        mirror = e.get("mirror", False)
        if not isinstance(mirror, bool):
            raise FormatError(f"{where}: 'mirror' must be true or false", path=path)
        subject = e.get("subject")
        if subject is not None and not isinstance(subject, str):
            raise FormatError(f"{where}: 'subject' must be a string", path=path)
        f = (path.parent / e["file"]).resolve()
        if not f.is_file():
            raise FormatError(f"{where}: take {e['file']} not found (paths are relative to the manifest)", path=path)
        entries.append(Entry(f, e["label"], start, end, subject, body, sim, i, mirror))
    return entries


def world_arrays(take: Take, body: int = 0):
    """``(times (F,), positions (F, 25, 3) Blender world, states (F, 25))`` of one body of a take."""
    ids = take.body_ids
    if body >= len(ids):
        raise ConfigError(f"the take has {len(ids)} bodies; body {body} asked for")
    t, p, s = take.arrays(ids[body])
    if take.header.space == "blender_world":
        return t, p, s
    return t, camera_pose_for(take.header, p, s).apply(p), s


@lru_cache(maxsize=32)
def _load(take_key: str, file: str, simulate_json: str | None, body: int):
    if simulate_json:
        opts = json.loads(simulate_json)
        speed = float(opts.pop("speed", 1.0))
        take, _ = simulate_bvh(file, **opts)
        t, p, s = world_arrays(take, body)
        return t / speed, p, s

    return world_arrays(read_take(file), body)


def entry_arrays(e: Entry):
    """World-space arrays of an entry's whole take (cached across entries of one take)."""
    sim = None
    speed = 1.0
    if e.simulate:
        sim = json.dumps(e.simulate, sort_keys=True)
        speed = float(e.simulate.get("speed", 1.0))
    t, p, s = _load(e.take_key, str(e.file), sim, e.body)
    return t, p, s, speed


@dataclass
class Dataset:
    """Window features with their labels, groups (source stretches), subjects and manifest entries.

    ``copy`` numbers the varied copies ``build_dataset(augment=N)`` adds for
    training: 0 for a real window, k for its k-th copy (``bags`` deals the copies
    into draws); ``augmented`` marks them. Evaluation uses only the real windows. ``sequences`` are
    the windows' angle-signal sequences for the nearest-neighbour model (``build_dataset(sequences=True)``).
    """

    features: np.ndarray
    labels: np.ndarray
    groups: np.ndarray
    subjects: np.ndarray
    starts: np.ndarray = field(default_factory=lambda: np.zeros(0))
    entries: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    copy: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    sequences: np.ndarray | None = None  # (N, S, 23) ``actions.window_sequence`` of every window, when asked for

    @property
    def augmented(self) -> np.ndarray:
        return self.copy > 0

    def subset(self, keep: np.ndarray) -> "Dataset":
        return Dataset(self.features[keep], self.labels[keep], self.groups[keep], self.subjects[keep],
                       self.starts[keep], self.entries[keep], self.copy[keep],
                       None if self.sequences is None else self.sequences[keep])

    def bags(self, count: int) -> np.ndarray | None:
        """Which of ``count`` draws each window trains in, for ``actions.train(bags=...)``: the copies of
        every real window dealt in order (copies 1..n to draw 0, n+1..2n to draw 1, …), real windows -1
        (in every draw). None for one draw (a single model)."""
        if count <= 1:
            return None
        copies = int(self.copy.max(initial=0))
        per_draw = copies // count
        if per_draw < 1 or copies != per_draw * count:
            raise ConfigError(f"{count} draws need a multiple of {count} augmented copies per window; "
                              f"the dataset has {copies}")
        return np.where(self.copy > 0, (self.copy - 1) // per_draw, -1)


def select_subjects(entries: list[Entry], subjects: str | None) -> list[Entry]:
    """The entries whose subject is in the comma-separated ``subjects`` (all when None)."""
    if not subjects:
        return entries
    wanted = {s.strip() for s in subjects.split(",") if s.strip()}
    chosen = [e for e in entries if e.subject in wanted]
    if not chosen:
        known = sorted({e.subject for e in entries if e.subject})
        raise ConfigError(f"no manifest entry has subject {', '.join(sorted(wanted))}; subjects: {', '.join(known)}")
    return chosen


def build_dataset(entries: list[Entry], config: actions.WindowConfig = actions.WindowConfig(), *,
                  augment: int = 0, seed: int = 0, mirror: bool | None = None,
                  feature_options: dict | None = None, augment_options: dict | None = None,
                  whole: bool = False, sequences: bool = False) -> Dataset:
    """Windows of every entry; an entry shorter than one window gives one window of its whole stretch.

    With ``whole`` every entry is one window, its whole stretch (one label per
    file, whatever its length: docs/EVALUATION.md §6 uses it for MSR Action3D).

    ``augment`` adds that many varied copies of every window (``core.actions.augment``:
    time warping, trimming, turning, tilting, size; mirrored for entries marked ``mirror``,
    or for every entry when ``mirror`` is True); each entry's copies come from a
    generator seeded by ``seed`` and the entry itself (``Entry.seed_key``), so an
    entry gets the same copies whichever other entries are read (a subset by
    ``--subjects`` trains on the copies the whole manifest would have made).
    ``feature_options`` go to ``window_features`` and ``augment_options`` to
    ``augment`` (the ablation switches normalisations and the tilt off with them). With
    ``sequences`` every window's ``actions.window_sequence`` is kept too (the nearest-neighbour model).
    """
    opts = dict(feature_options or {})
    aug_opts = dict(augment_options or {})
    feats, labels, groups, subjects, starts, index, copy, seqs = [], [], [], [], [], [], [], []
    for e in entries:
        t, p, _s, speed = entry_arrays(e)
        rng = np.random.default_rng([seed, e.seed_key])
        # A stretch given in source seconds is scaled with the playback speed.
        start = None if e.start is None else e.start / speed
        end = None if e.end is None else e.end / speed
        cut = actions.WindowConfig(length=np.inf, hop=np.inf, samples=config.samples) if whole else config
        for t0, _t1, wt, wp in actions.window_frames(t, p, cut, start, end, whole_if_short=True):
            flip = e.mirror if mirror is None else mirror
            copies = [(wt, wp)] + [actions.augment(wt, wp, rng, mirror=flip, **aug_opts) for _ in range(augment)]
            for k, (ct, cp) in enumerate(copies):
                feats.append(actions.window_features(ct, cp, config.samples, **opts))
                if sequences:
                    seqs.append(actions.window_sequence(ct, cp, config.samples))
                labels.append(e.label)
                groups.append(e.group)
                subjects.append(e.subject or e.group)
                starts.append(t0)
                index.append(e.index)
                copy.append(k)
    if not feats:
        raise ConfigError("the manifest gives no window; every stretch needs at least four frames with a body")
    return Dataset(np.array(feats), np.array(labels, dtype=str), np.array(groups, dtype=str),
                   np.array(subjects, dtype=str), np.array(starts), np.array(index, dtype=int),
                   np.array(copy, dtype=int), np.array(seqs) if sequences else None)
