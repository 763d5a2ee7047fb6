"""Bone-mapping presets: which performer segment drives which bone, loaded from ``presets/*.json``.

A preset maps target bones to performer segments of the canonical body
(docs/DESIGN.md#retargeting) and carries what later stages need (IK chains, a human range-of-motion
table, the root and foot bones). The schema is documented in docs/PRESETS.md;
``load_preset`` validates a file and names the key, bone or joint that is wrong.
``auto_detect`` finds the preset (and the name prefix, e.g. ``mixamorig9:``)
that fits an armature's bone names best.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from ..errors import ConfigError, RigError
from .skeleton import J

FORMAT = "kinect_retarget.preset"
VERSION = 1
PRESET_DIR = Path(__file__).resolve().parents[1] / "presets"
"""The bundled presets: ``kinect_retarget/presets/``, inside the package in a checkout and in the extension."""

IK_CHAIN_NAMES = ("spine", "arm.L", "arm.R", "leg.L", "leg.R")
KINDS = ("humanoid", "non_humanoid")
_TWIST_KINDS = ("line", "hinge")


@dataclass(frozen=True)
class Twist:
    """What fixes a bone's roll about its own direction.

    ``kind == "line"``: the captured direction ``joints[0] → joints[1]`` matches
    the rig's ``bones[0]`` head → ``bones[1]`` head (pelvis: hip line, chest:
    shoulder line, hand: hand → thumb).
    ``kind == "hinge"``: the bend of ``joints`` (base, middle, end; e.g.
    shoulder–elbow–wrist) — the part of ``middle → end`` perpendicular to
    ``base → middle`` — matches ``rest_bend``, the direction the limb bends
    toward at rest in the rig's facing frame (x: the rig's left, y: its back,
    z: up; ``[0, -1, 0]`` for an elbow, ``[0, 1, 0]`` for a knee).
    """

    kind: str
    joints: tuple[str, ...]
    bones: tuple[str, ...] = ()
    rest_bend: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class BoneMap:
    """One target bone driven by the performer segment ``base → lead``.

    ``base``/``lead`` are canonical joint names, first choice first (later
    ones are fallbacks for joint sets that lack the first, e.g. OpenNI has no
    wrist). ``lead_bone`` candidates name the bone whose head stands for the
    lead joint; the rest direction is from this bone's head toward it (its
    own tail when none exists in the rig). ``remap (3, 3)`` turns the
    captured direction (character space) before use, ``gain`` scales its
    angle away from ``neutral`` (non-humanoid rigs); ``required`` bones must
    exist for the preset to fit a rig.
    """

    bone: str
    base: tuple[str, ...]
    lead: tuple[str, ...]
    lead_bone: tuple[str, ...] = ()
    twist: Twist | None = None
    remap: np.ndarray | None = None
    gain: float = 1.0
    neutral: tuple[float, float, float] | None = None
    required: bool = True
    aliases: tuple[str, ...] = ()


@dataclass(frozen=True)
class IKChain:
    """An IK chain for the IK stage: ``tip`` bone, ``length`` bones, target and pole joints."""

    name: str
    tip: str
    length: int
    target_joint: str
    pole_joint: str | None = None


@dataclass
class Preset:
    """A bone-mapping preset (see docs/PRESETS.md for the JSON form)."""

    name: str
    bones: list[BoneMap]
    kind: str = "humanoid"
    description: str = ""
    root_bone: str | None = None
    foot_bones: dict[str, str] = field(default_factory=dict)
    ik_chains: dict[str, IKChain] = field(default_factory=dict)
    limits: dict[str, dict[str, tuple[float, float, float]]] = field(default_factory=dict)
    allow_prefix: bool = True
    source: str | None = None

    def bone_names(self) -> list[str]:
        return [b.bone for b in self.bones]

    def entry(self, bone: str) -> BoneMap:
        for b in self.bones:
            if b.bone == bone:
                return b
        raise ConfigError(f"preset {self.name!r} maps no bone {bone!r}")

    def rig_names(self) -> list[str]:
        """Every bone name the preset refers to (mapped, lead, twist, root, feet, IK tips)."""
        names: dict[str, None] = {}
        for b in self.bones:
            names[b.bone] = None
        for b in self.bones:
            for n in b.lead_bone:
                names.setdefault(n, None)
            if b.twist is not None:
                for n in b.twist.bones:
                    names.setdefault(n, None)
        for n in [self.root_bone, *self.foot_bones.values(), *(c.tip for c in self.ik_chains.values())]:
            if n:
                names.setdefault(n, None)
        return list(names)


# ---------------------------------------------------------------- parsing and validation


def _where(source: str | None, name: str) -> str:
    return f"preset {name!r}" + (f" ({source})" if source else "")


def _joints(value, where: str, key: str) -> tuple[str, ...]:
    names = (value,) if isinstance(value, str) else tuple(value or ())
    if not names:
        raise ConfigError(f"{where}: {key} is empty; give a canonical joint name such as 'ElbowLeft'")
    for n in names:
        if n not in J:
            raise ConfigError(f"{where}: {key} names unknown joint {n!r}; known joints: {', '.join(J)}")
    return names


def _vec3(value, where: str, key: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        v = ()
    if len(v) != 3 or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-9:
        raise ConfigError(f"{where}: {key} must be a non-zero [x, y, z], got {value!r}")
    return v  # type: ignore[return-value]


def _names(value, where: str, key: str) -> tuple[str, ...]:
    names = (value,) if isinstance(value, str) else tuple(value or ())
    if not all(isinstance(n, str) and n for n in names):
        raise ConfigError(f"{where}: {key} must be a bone name or a list of bone names, got {value!r}")
    return names


def _parse_twist(d, where: str) -> Twist:
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: twist must be an object with 'line' or 'hinge'")
    kinds = [k for k in _TWIST_KINDS if k in d]
    if len(kinds) != 1:
        raise ConfigError(f"{where}: twist needs exactly one of 'line' or 'hinge', got keys {sorted(d)}")
    kind = kinds[0]
    joints = _joints(d[kind], where, f"twist.{kind}")
    if kind == "line":
        if len(joints) != 2:
            raise ConfigError(f"{where}: twist.line needs two joints [from, to], got {list(joints)}")
        bones = _names(d.get("bones"), where, "twist.bones")
        if len(bones) != 2:
            raise ConfigError(f"{where}: twist.bones needs the two rig bones whose heads stand for "
                              f"{joints[0]} and {joints[1]}")
        return Twist("line", joints, bones)
    if len(joints) != 3:
        raise ConfigError(f"{where}: twist.hinge needs three joints [base, middle, end], got {list(joints)}")
    return Twist("hinge", joints, (), _vec3(d.get("rest_bend"), where, "twist.rest_bend"))


def _parse_bone(bone: str, d, where_preset: str) -> BoneMap:
    where = f"{where_preset}, bone {bone!r}"
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: expected an object with 'base' and 'lead'")
    known = {"base", "lead", "base_fallbacks", "lead_fallbacks", "lead_bone", "twist", "remap", "gain",
             "neutral", "required", "aliases", "comment"}
    unknown = set(d) - known
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(known)}")
    if "base" not in d or "lead" not in d:
        raise ConfigError(f"{where}: needs both 'base' and 'lead' joints")
    base = _joints(d["base"], where, "base") + tuple(_joints(d["base_fallbacks"], where, "base_fallbacks")
                                                    if d.get("base_fallbacks") else ())
    lead = _joints(d["lead"], where, "lead") + tuple(_joints(d["lead_fallbacks"], where, "lead_fallbacks")
                                                    if d.get("lead_fallbacks") else ())
    if base[0] == lead[0]:
        raise ConfigError(f"{where}: base and lead are the same joint {base[0]!r}")
    remap = None
    if d.get("remap") is not None:
        remap = np.asarray(d["remap"], dtype=np.float64)
        if remap.shape != (3, 3) or not np.all(np.isfinite(remap)) or abs(np.linalg.det(remap)) < 1e-6:
            raise ConfigError(f"{where}: remap must be an invertible 3×3 matrix (rows), got {d['remap']!r}")
    gain = float(d.get("gain", 1.0))
    if not np.isfinite(gain) or gain <= 0:
        raise ConfigError(f"{where}: gain must be a positive number, got {d.get('gain')!r}")
    return BoneMap(
        bone=bone, base=base, lead=lead,
        lead_bone=_names(d.get("lead_bone"), where, "lead_bone"),
        twist=None if d.get("twist") is None else _parse_twist(d["twist"], where),
        remap=remap, gain=gain,
        neutral=None if d.get("neutral") is None else _vec3(d["neutral"], where, "neutral"),
        required=bool(d.get("required", True)),
        aliases=_names(d.get("aliases"), where, "aliases"),
    )


def _parse_limits(d, where: str) -> dict[str, dict[str, tuple[float, float, float]]]:
    if d is None:
        return {}
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: limits must map bone names to {{'min': [x,y,z], 'max': [x,y,z]}}")
    out = {}
    for bone, lim in d.items():
        if bone == "comment":
            continue
        if not isinstance(lim, Mapping) or "min" not in lim or "max" not in lim:
            raise ConfigError(f"{where}: limits of bone {bone!r} need 'min' and 'max' (degrees, X Y Z)")
        lo = tuple(float(v) for v in lim["min"])
        hi = tuple(float(v) for v in lim["max"])
        if len(lo) != 3 or len(hi) != 3 or any(a > b for a, b in zip(lo, hi)):
            raise ConfigError(f"{where}: limits of bone {bone!r}: min {lo} must be 3 values each ≤ max {hi}")
        out[bone] = {"min": lo, "max": hi}
    return out


def _parse_ik(d, where: str) -> dict[str, IKChain]:
    if d is None:
        return {}
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: ik_chains must be an object keyed by chain name")
    out = {}
    for name, c in d.items():
        if name not in IK_CHAIN_NAMES:
            raise ConfigError(f"{where}: unknown IK chain {name!r}; chains are {', '.join(IK_CHAIN_NAMES)}")
        if not isinstance(c, Mapping) or not isinstance(c.get("tip"), str):
            raise ConfigError(f"{where}: IK chain {name!r} needs a 'tip' bone name")
        length = int(c.get("length", 2))
        if length < 1:
            raise ConfigError(f"{where}: IK chain {name!r} length must be ≥ 1, got {length}")
        target = _joints(c.get("target"), where, f"ik_chains.{name}.target")[0]
        pole = None if c.get("pole") is None else _joints(c["pole"], where, f"ik_chains.{name}.pole")[0]
        out[name] = IKChain(name, c["tip"], length, target, pole)
    return out


def preset_from_dict(d: object, *, source: str | None = None) -> Preset:
    """Validate and build a ``Preset`` from its JSON object; ``ConfigError`` names what is wrong."""
    if not isinstance(d, Mapping):
        raise ConfigError(f"preset {source or ''}: expected a JSON object at the top")
    name = d.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"preset {source or ''}: missing 'name'")
    where = _where(source, name)
    if d.get("format") != FORMAT:
        raise ConfigError(f"{where}: 'format' must be {FORMAT!r}, got {d.get('format')!r}")
    if d.get("version") != VERSION:
        raise ConfigError(f"{where}: version {d.get('version')!r} is not supported (this build reads {VERSION})")
    kind = d.get("kind", "humanoid")
    if kind not in KINDS:
        raise ConfigError(f"{where}: kind must be one of {KINDS}, got {kind!r}")
    bones_d = d.get("bones")
    if not isinstance(bones_d, Mapping) or not bones_d:
        raise ConfigError(f"{where}: 'bones' must map at least one bone name to its segment")
    bones = [_parse_bone(b, v, where) for b, v in bones_d.items() if b != "comment"]
    foot = d.get("foot_bones") or {}
    if not isinstance(foot, Mapping) or set(foot) - {"left", "right"}:
        raise ConfigError(f"{where}: foot_bones must be {{'left': bone, 'right': bone}}")
    root = d.get("root_bone")
    if root is not None and not isinstance(root, str):
        raise ConfigError(f"{where}: root_bone must be a bone name")
    return Preset(
        name=name, bones=bones, kind=kind, description=str(d.get("description", "")),
        root_bone=root, foot_bones=dict(foot), ik_chains=_parse_ik(d.get("ik_chains"), where),
        limits=_parse_limits(d.get("limits"), where), allow_prefix=bool(d.get("allow_prefix", True)),
        source=source,
    )


def preset_to_dict(p: Preset) -> dict:
    """The JSON object of ``p`` (``preset_from_dict(preset_to_dict(p))`` gives ``p`` back)."""
    bones = {}
    for b in p.bones:
        e: dict = {"base": b.base[0], "lead": b.lead[0]}
        if len(b.base) > 1:
            e["base_fallbacks"] = list(b.base[1:])
        if len(b.lead) > 1:
            e["lead_fallbacks"] = list(b.lead[1:])
        if b.lead_bone:
            e["lead_bone"] = list(b.lead_bone)
        if b.twist is not None:
            t = b.twist
            e["twist"] = ({"line": list(t.joints), "bones": list(t.bones)} if t.kind == "line"
                          else {"hinge": list(t.joints), "rest_bend": list(t.rest_bend)})
        if b.remap is not None:
            e["remap"] = b.remap.tolist()
        if b.gain != 1.0:
            e["gain"] = b.gain
        if b.neutral is not None:
            e["neutral"] = list(b.neutral)
        if not b.required:
            e["required"] = False
        if b.aliases:
            e["aliases"] = list(b.aliases)
        bones[b.bone] = e
    out = {"format": FORMAT, "version": VERSION, "name": p.name, "description": p.description, "kind": p.kind,
           "allow_prefix": p.allow_prefix, "root_bone": p.root_bone, "foot_bones": p.foot_bones, "bones": bones}
    if p.ik_chains:
        out["ik_chains"] = {n: {"tip": c.tip, "length": c.length, "target": c.target_joint,
                                **({"pole": c.pole_joint} if c.pole_joint else {})} for n, c in p.ik_chains.items()}
    if p.limits:
        out["limits"] = {b: {"min": list(v["min"]), "max": list(v["max"])} for b, v in p.limits.items()}
    return out


def preset_path(name_or_path: str | os.PathLike) -> Path:
    """The file of a bundled preset named ``name_or_path``, or ``name_or_path`` itself as a path."""
    path = Path(name_or_path)
    if path.suffix != ".json" and not path.exists():
        path = PRESET_DIR / f"{name_or_path}.json"
        if not path.exists():
            raise ConfigError(f"unknown preset {str(name_or_path)!r}; bundled presets: {', '.join(bundled_names())}"
                              " (or give the path of a preset .json)")
    return path


def preset_files(preset: str) -> list[Path]:
    """The files ``retarget.bind_preset(rest, preset)`` reads: every bundled preset for ``"auto"``, else one."""
    if preset in ("", "auto"):
        return [PRESET_DIR / f"{n}.json" for n in bundled_names()]
    return [preset_path(preset)]


def preset_files_version(preset: str) -> tuple:
    """What ``preset_files(preset)`` are now: each path with its ``(mtime_ns, size)``, the key ``load_preset``
    caches a parsed file under (``(None, None)`` for a file that cannot be read: loading it says why)."""
    version = []
    for path in preset_files(preset):
        try:
            stat = path.stat()
            version.append((str(path), stat.st_mtime_ns, stat.st_size))
        except OSError:
            version.append((str(path), None, None))
    return tuple(version)


def load_preset(name_or_path: str | os.PathLike) -> Preset:
    """A bundled preset by name (``"mixamo"``) or any preset file by path."""
    path = preset_path(name_or_path)
    try:
        stat = path.stat()
    except FileNotFoundError:
        raise ConfigError(f"preset file {path} does not exist") from None
    return _copied(_parsed_preset(str(path), stat.st_mtime_ns, stat.st_size))


@lru_cache(maxsize=64)
def _parsed_preset(path: str, mtime_ns: int, size: int) -> Preset:
    """The preset file at ``path`` as it is at ``mtime_ns``/``size`` (those make the cache key: an edited
    file is read again). A batch worker binds a preset every take; parsing the bundled ones cost ~10 ms."""
    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"preset file {path} does not exist") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(f"preset file {path}: not valid JSON ({e})") from None
    return preset_from_dict(d, source=path)


def _copied(p: Preset) -> Preset:
    """A copy of ``p`` that shares nothing mutable with it (its bone maps and IK chains are frozen), so
    whoever gets a cached preset cannot change the next caller's."""
    return replace(p, bones=list(p.bones), foot_bones=dict(p.foot_bones), ik_chains=dict(p.ik_chains),
                   limits={b: dict(v) for b, v in p.limits.items()})


def save_preset(preset: Preset, path: str | os.PathLike) -> Path:
    """Write ``preset`` as JSON (atomically: a temporary file renamed over ``path``)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(preset_to_dict(preset), indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def bundled_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.json"))


def bundled_presets() -> list[Preset]:
    """Every preset in ``presets/``, loaded and validated."""
    return [load_preset(p) for p in preset_files("auto")]


def user_preset(base: Preset, bone_map: Mapping[str, str], *, name: str) -> Preset:
    """A copy of ``base`` with its bone names replaced through ``bone_map`` (preset name → rig name).

    This is how a user's own map is saved: the resolved names become the
    preset's names, so it loads onto the same rig without any detection.
    """
    def rn(n: str) -> str:
        return bone_map.get(n, n)

    bones = []
    for b in base.bones:
        if b.bone not in bone_map:
            continue
        tw = b.twist
        if tw is not None and tw.kind == "line":
            tw = Twist("line", tw.joints, tuple(rn(n) for n in tw.bones))
        bones.append(BoneMap(bone=rn(b.bone), base=b.base, lead=b.lead,
                             lead_bone=tuple(rn(n) for n in b.lead_bone), twist=tw, remap=b.remap, gain=b.gain,
                             neutral=b.neutral, required=b.required))
    if not bones:
        raise ConfigError(f"user preset {name!r}: the bone map maps none of {base.name!r}'s bones")
    chains = {k: IKChain(c.name, rn(c.tip), c.length, c.target_joint, c.pole_joint) for k, c in base.ik_chains.items()}
    return Preset(name=name, bones=bones, kind=base.kind, description=f"user map based on {base.name}",
                  root_bone=rn(base.root_bone) if base.root_bone else None,
                  foot_bones={k: rn(v) for k, v in base.foot_bones.items()}, ik_chains=chains,
                  limits={rn(k): v for k, v in base.limits.items()}, allow_prefix=False)


# ---------------------------------------------------------------- matching onto a rig


@lru_cache(maxsize=4096)  # every preset normalises every bone of the rig: the same few hundred names
def _normalise(name: str) -> str:
    """Lower case without separators, for alias matching: ``Upper_Arm.L`` → ``upperarml``."""
    return "".join(ch for ch in name.lower() if ch.isalnum())


@dataclass
class MatchReport:
    """How a preset fitted a rig: the prefix found, what mapped, what did not."""

    preset: str
    prefix: str
    mapped: dict[str, str]
    missing_required: list[str]
    missing_optional: list[str]
    score: float

    def __str__(self) -> str:
        lines = [f"preset {self.preset!r}: {len(self.mapped)} bones mapped"
                 + (f", prefix {self.prefix!r}" if self.prefix else "")]
        if self.missing_required:
            lines.append("  not found (required): " + ", ".join(self.missing_required))
        if self.missing_optional:
            lines.append("  not found (optional): " + ", ".join(self.missing_optional))
        return "\n".join(lines)


def match_preset(preset: Preset, rig_bones: Sequence[str]) -> MatchReport:
    """Resolve every name ``preset`` uses onto ``rig_bones`` (exact, prefixed, un-prefixed, alias)."""
    rig = list(rig_bones)
    rig_set = set(rig)
    wanted = preset.rig_names()
    prefix = ""
    if preset.allow_prefix:
        # The prefix is whatever most wanted names are preceded by (mixamorig:, mixamorig9:, none ...).
        counts: Counter[str] = Counter()
        for w in wanted:
            for r in rig:
                if r != w and r.endswith(w) and _plausible_prefix(r[: len(r) - len(w)]):
                    counts[r[: len(r) - len(w)]] += 1
            if w in rig_set:
                counts[""] += 1
        if counts:
            prefix = max(counts.items(), key=lambda kv: (kv[1], -len(kv[0])))[0]
    normalised = {}
    for r in rig:
        normalised.setdefault(_normalise(r), r)
    resolved: dict[str, str] = {}
    exact = 0
    for w in wanted:
        hit = None
        if prefix + w in rig_set:
            hit, exact = prefix + w, exact + 1
        elif w in rig_set:
            hit, exact = w, exact + 1  # a bone that lacks the prefix
        else:
            aliases = preset.entry(w).aliases if w in preset.bone_names() else ()
            for a in aliases:
                if prefix + a in rig_set:
                    hit = prefix + a
                    break
                if a in rig_set:
                    hit = a
                    break
            if hit is None and preset.allow_prefix:
                for cand in (w, *aliases):
                    hit = normalised.get(_normalise(prefix + cand)) or normalised.get(_normalise(cand))
                    if hit:
                        break
        if hit is not None:
            resolved[w] = hit
    missing_req = [b.bone for b in preset.bones if b.required and b.bone not in resolved]
    missing_opt = [b.bone for b in preset.bones if not b.required and b.bone not in resolved]
    n_map = len(preset.bones)
    mapped_entries = sum(1 for b in preset.bones if b.bone in resolved)
    # Fraction of the preset's bones found, then (tie-break) how many were exact, then a shorter prefix.
    score = mapped_entries / n_map + 1e-3 * exact / max(1, len(wanted)) - 1e-6 * len(prefix)
    return MatchReport(preset.name, prefix, resolved, missing_req, missing_opt, score)


def _plausible_prefix(p: str) -> bool:
    """Prefixes a character pipeline writes (``mixamorig``, ``mixamorig9:``, ``Armature_``), not ``DEF-``."""
    return bool(p) and p.upper() not in ("DEF-", "ORG-", "MCH-", "VIS-", "CTRL-", "DEF_", "ORG_", "MCH_") \
        and not p.endswith(("Left", "Right", "left", "right", "Hand", "Index", "Middle", "Ring", "Pinky",
                            "Thumb", "Up", "Fore", "Toe", "Head"))


def auto_detect(bone_names: Sequence[str], presets: Iterable[Preset] | None = None
                ) -> tuple[Preset, dict[str, str], MatchReport]:
    """The preset that fits ``bone_names`` best: ``(preset, bone_map preset name → rig name, report)``.

    Only presets whose required bones are all present qualify. A rig that
    none fits raises ``RigError`` naming, for the closest preset, the bones
    it lacks.
    """
    presets = list(presets) if presets is not None else bundled_presets()
    reports = [(p, match_preset(p, bone_names)) for p in presets]
    fitting = [(p, r) for p, r in reports if not r.missing_required and r.mapped]
    if not fitting:
        best_p, best_r = max(reports, key=lambda pr: pr[1].score)
        raise RigError(
            f"no bone-mapping preset fits this armature ({len(bone_names)} bones); the closest, "
            f"{best_p.name!r}, lacks {', '.join(best_r.missing_required[:8])}"
            f"{' …' if len(best_r.missing_required) > 8 else ''}. Pick a preset with --preset NAME, or save "
            "your own map (docs/PRESETS.md)")
    preset, report = max(fitting, key=lambda pr: pr[1].score)
    return preset, report.mapped, report


def resolve(preset: Preset, bone_names: Sequence[str]) -> tuple[dict[str, str], MatchReport]:
    """Map a named preset onto a rig; ``RigError`` names the required bones the rig lacks."""
    report = match_preset(preset, bone_names)
    if report.missing_required:
        raise RigError(f"preset {preset.name!r} does not fit this armature: no bone "
                       f"{', '.join(repr(b) for b in report.missing_required)}"
                       f" (looked for prefix {report.prefix!r}); pick another preset or edit the map")
    return report.mapped, report


__all__ = [
    "Twist", "BoneMap", "IKChain", "Preset", "MatchReport", "PRESET_DIR", "load_preset", "save_preset",
    "preset_from_dict", "preset_to_dict", "bundled_names", "bundled_presets", "user_preset", "match_preset",
    "auto_detect", "resolve",
]
