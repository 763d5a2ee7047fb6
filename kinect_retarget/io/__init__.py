"""Recording formats: ``read_take(path)`` opens any supported file as a ``Take``; ``FORMATS`` lists them.

Each format lives in its own module (``krec``, ``ntu``, ``labanotation``,
``keraal``, ``msr_action3d``, ``generic_csv``, ``uiprmd``; ``bvh`` for optical mocap). The format is chosen
from the extension and, where an extension is shared (``.csv``, ``.txt``),
by sniffing the first line. Nothing here imports bpy.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ..core.skeleton import Take
from ..errors import ConfigError, FormatError
from . import bvh, generic_csv, keraal, krec, labanotation, msr_action3d, ntu, uiprmd


@dataclass(frozen=True)
class FormatInfo:
    """One importable format: its key, file extensions, what it is and whether it can be written."""

    key: str
    extensions: tuple[str, ...]
    description: str
    writable: bool


FORMATS: dict[str, FormatInfo] = {f.key: f for f in (
    FormatInfo("krec", (".krec",), "Kinect Retarget take (NDJSON, docs/FORMATS.md), any joint set", True),
    FormatInfo("ntu", (".skeleton",), "NTU RGB+D skeleton text (Kinect v2, 30 fps, up to 6 bodies)", True),
    FormatInfo("labanotation", (".csv",),
               "Kinect v2 CSV in the Microsoft Labanotation Suite layout (100 ns ticks, 25 x (x, y, z, state))",
               True),
    FormatInfo("generic_csv", (".csv",), "documented generic joint CSV (header of <Joint>_x/_y/_z/_s columns)",
               True),
    FormatInfo("keraal_kinect", (".txt",), "KERAAL Kinect v2 text (25 x position + quaternion x-y-z-w)", True),
    FormatInfo("msr_action3d", (".txt",),
               "MSR Action3D skeleton text (Kinect v1, 20 x (x, y, z, confidence) lines a frame, 15 fps)", False),
    FormatInfo("keraal_vicon", (".txt",),
               "KERAAL Vicon text (17 targets, mm): arrays by segment via keraal.read_keraal_vicon, not a Take",
               False),
    FormatInfo("ui_prmd", (".txt", ".txt.gz"),
               "UI-PRMD Kinect v2 pair (<take>_positions / _angles, 22 joints: offsets + Euler angles)", False),
    FormatInfo("bvh", (".bvh",), "BVH optical mocap, read as a Kinect-like take (io.bvh.bvh_to_take)", False),
)}


def _first_line(path: Path) -> str:
    with open(path, "rb") as fh:
        raw = fh.read(64 * 1024)
    for line in raw.decode("utf-8-sig", errors="replace").splitlines():
        if line.strip():
            return line
    return ""


def sniff_format(path: str | os.PathLike) -> str:
    """The ``FORMATS`` key of a file, from its extension and first line; ``FormatError`` if unknown."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    ext = path.suffix.lower()
    if ext == ".krec":
        return "krec"
    if ext == ".skeleton":
        return "ntu"
    if ext == ".bvh":
        return "bvh"
    if uiprmd.is_uiprmd_name(path):
        return "ui_prmd"  # its lines are checked by the reader (a .gz cannot be sniffed as text)
    first = _first_line(path)
    if ext in (".csv", ".txt") and not first:
        raise FormatError(f"empty file: no {ext} take data", path=path, line=1)
    if ext == ".csv":
        if labanotation.looks_like_labanotation(first):
            return "labanotation"
        if generic_csv.looks_like_generic_csv(first):
            return "generic_csv"
        raise FormatError("this CSV is neither the Labanotation layout (101 numbers a row) nor a generic joint "
                          "CSV (a header row starting with 't'); see docs/FORMATS.md", path=path, line=1)
    if ext == ".txt":
        if uiprmd.looks_like_uiprmd(first):
            raise FormatError("this looks like a UI-PRMD table (66 comma-separated values a line); name it "
                              "<take>_positions.txt or <take>_angles.txt beside its twin", path=path, line=1)
        columns = keraal.columns_of(first)
        if columns == keraal.KINECT_COLUMNS:
            return "keraal_kinect"
        if columns == keraal.VICON_COLUMNS:
            return "keraal_vicon"
        if msr_action3d.looks_like_msr(first):
            return "msr_action3d"
        raise FormatError(f"a .txt take must be KERAAL Kinect ({keraal.KINECT_COLUMNS} values a line), KERAAL Vicon "
                          f"({keraal.VICON_COLUMNS}) or MSR Action3D ({msr_action3d.COLUMNS}); this one has {columns}",
                          path=path, line=1)
    if first.lstrip().startswith("{") and '"krec"' in first:
        return "krec"  # a take file under another name
    known = sorted({e for f in FORMATS.values() for e in f.extensions})
    raise FormatError(f"unknown take format {ext or '(no extension)'!r}; readable: {', '.join(known)}", path=path)


def read_take(path: str | os.PathLike, *, format: str | None = None, **options) -> Take:
    """Read any supported recording as a ``Take``, choosing the reader by extension and content.

    ``format`` forces a ``FORMATS`` key; ``options`` go to that reader (for
    example ``fps=`` for NTU and KERAAL). KERAAL Vicon files are not bodies of a
    joint set: read them with ``keraal.read_keraal_vicon``.
    """
    path = Path(path)
    key = format or sniff_format(path)
    if key not in FORMATS:
        raise ConfigError(f"unknown format {key!r}; known: {', '.join(FORMATS)}")
    if key == "krec":
        return krec.read_krec(path, **options)
    if key == "ntu":
        return ntu.read_ntu(path, **options)
    if key == "labanotation":
        return labanotation.read_labanotation_csv(path, **options)
    if key == "generic_csv":
        return generic_csv.read_generic_csv(path, **options)
    if key == "keraal_kinect":
        return keraal.read_keraal_kinect(path, **options)
    if key == "msr_action3d":
        return msr_action3d.read_msr_action3d(path, **options)
    if key == "ui_prmd":
        return uiprmd.read_uiprmd(path, **options)
    if key == "keraal_vicon":
        raise FormatError("a KERAAL Vicon file holds 17 rigid-body targets, not a Kinect body; read it with "
                          "kinect_retarget.io.keraal.read_keraal_vicon (it is ground truth for evaluation)",
                          path=path)
    return bvh.bvh_to_take(path, **options)
