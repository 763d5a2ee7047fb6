"""Write the synthetic UI-PRMD pair in samples/ui_prmd/ (our own invented body: no UI-PRMD data in it).

A 24-frame knee bend in the UI-PRMD layout (kinect_retarget/io/uiprmd.py):
the positions file holds the Waist's absolute position and every other
joint's offset in its parent's frame (cm), the angles file each joint's
X, Y, Z Euler angles (degrees). The hips flex and the knees bend back
about X while the Waist drops; the whole body is turned 10 degrees about
the vertical (the Waist's Y angle). Run: ``python tools/make_uiprmd_sample.py``.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent.parent / "samples" / "ui_prmd"
FRAMES = 24
# Offsets (cm) of each joint from its parent, in the UI-PRMD joint order; +x is the body's left, +y up.
OFFSETS = np.array([
    [0.0, 90.0, -250.0], [0.0, 28.0, 0.0], [0.0, 22.0, 0.0], [0.0, 1.0, 0.0], [0.0, 6.0, 0.0], [0.0, 16.0, 0.0],
    [1.5, -0.5, 0.0], [16.0, 0.0, 0.0], [27.0, 0.0, 0.0], [23.0, 0.0, 0.0],
    [-1.5, -0.5, 0.0], [-16.0, 0.0, 0.0], [-27.0, 0.0, 0.0], [-23.0, 0.0, 0.0],
    [8.0, 0.0, 0.0], [0.0, -38.0, 0.0], [0.0, -38.0, 0.0], [0.0, 0.0, 12.0],
    [-8.0, 0.0, 0.0], [0.0, -38.0, 0.0], [0.0, -38.0, 0.0], [0.0, 0.0, 12.0],
])
ARMS_DOWN = {7: -80.0, 11: 80.0}  # the upper arms' Z angles: hanging beside the body


def tables(frames: int = FRAMES, *, depth: float = 1.0, lean_deg: float = 0.0,
           size: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(positions, angles)`` each ``(frames, 66)``.

    The defaults are the committed sample. ``depth`` scales the bend, ``lean_deg`` leans the trunk to the side
    (the Spine's Z angle) at the bottom of the bend, ``size`` scales the body's offsets (tests make people and
    repetitions from these).
    """
    bend = 0.5 - 0.5 * np.cos(np.linspace(0.0, 2.0 * np.pi, frames))  # 0 → 1 → 0
    pos = np.repeat(OFFSETS[None], frames, axis=0)
    pos[:, 1:] *= size
    ang = np.zeros((frames, 22, 3))
    pos[:, 0, 1] -= 20.0 * depth * size * bend
    ang[:, 0, 1] = 10.0
    ang[:, 1, 2] = lean_deg * bend
    for hip, knee in ((14, 15), (18, 19)):
        ang[:, hip, 0] = -50.0 * depth * bend  # thigh forward (toward the body's +z front)
        ang[:, knee, 0] = 90.0 * depth * bend  # shank back
    for joint, z in ARMS_DOWN.items():
        ang[:, joint, 2] = z
    return pos.reshape(frames, -1), ang.reshape(frames, -1)


def write_pair(stem: Path, positions: np.ndarray, angles: np.ndarray, *, suffix: str = ".txt") -> None:
    """``<stem>_positions<suffix>`` and ``<stem>_angles<suffix>`` (``suffix`` ``.txt.gz``: gzipped)."""
    for name, table in (("positions", positions), ("angles", angles)):
        text = "\n".join(",".join(f"{v:.6f}" for v in row) for row in table) + "\n"
        path = stem.parent / f"{stem.name}_{name}{suffix}"
        if suffix.endswith(".gz"):
            with gzip.open(path, "wt") as fh:
                fh.write(text)
        else:
            path.write_text(text)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    write_pair(OUT / "synthetic_m00_s00_e01", *tables())


if __name__ == "__main__":
    main()
