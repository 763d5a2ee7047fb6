"""Writes samples/ntu/synthetic_two_body.skeleton: a synthetic file in the NTU RGB+D layout (no NTU data in it).

Two bodies built from the bundled Labanotation CSVs (real Kinect v2 poses,
MIT licence): body A from Ges01_wavehand, body B from Ges04_comehere moved
0.9 m to the sensor's left and 0.4 m back. 60 frames at 30 fps; body B is
absent in frames 20-34 (it left the view) and frames 50-51 have no body at
all. Orientations are made up (a slow turn about +Y, per-joint offset) and
all zero on the leaf joints as Kinect v2 reports them. Body ids exceed 2**53
like NTU's. Run from the repository root:

    python samples/ntu/make_synthetic.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from kinect_retarget.core.skeleton import J, Body, Frame, Take, TakeHeader  # noqa: E402  (path set above)
from kinect_retarget.io.labanotation import read_labanotation_csv  # noqa: E402
from kinect_retarget.io.ntu import read_ntu, write_ntu  # noqa: E402

FRAMES = 60
ABSENT_B = range(20, 35)
EMPTY = (50, 51)
ID_A, ID_B = "72057594037931648", "72057594037931901"
LEAVES = ("Head", "FootLeft", "FootRight", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight")


def _orientations(frame: int, phase: float) -> np.ndarray:
    """``(25, 4)`` w-x-y-z unit quaternions: a turn about +Y growing with time; leaves all zero."""
    angles = 0.01 * frame + phase + 0.05 * np.arange(25)
    q = np.stack([np.cos(angles / 2), np.zeros(25), np.sin(angles / 2), np.zeros(25)], axis=1)
    q[[J[n] for n in LEAVES]] = 0.0
    return np.round(q, 7)


def build() -> Take:
    samples = HERE.parent / "labanotation"
    a = read_labanotation_csv(samples / "Ges01_wavehand.csv")
    b = read_labanotation_csv(samples / "Ges04_comehere.csv")
    frames = []
    for i in range(FRAMES):
        bodies = []
        if i not in EMPTY:
            ba = a.frames[i].bodies[0]
            bodies.append(Body(id=ID_A, positions=np.round(ba.positions, 6), states=ba.states.copy(),
                               orientations=_orientations(i, 0.0), hands=(2, 3), clipped=0))
            if i not in ABSENT_B:
                bb = b.frames[i].bodies[0]
                states = bb.states.copy()
                states[J["HandTipRight"]] = 1  # inferred, as Kinect marks fingertips it guesses
                bodies.append(Body(id=ID_B, positions=np.round(bb.positions + [0.9, 0.0, 0.4], 6), states=states,
                                   orientations=_orientations(i, 0.5), hands=(4, 1), clipped=8 if i < 5 else 0))
        frames.append(Frame(t=i / 30.0, seq=i, bodies=bodies))
    return Take(TakeHeader(source="synthetic"), frames)


if __name__ == "__main__":
    out = write_ntu(HERE / "synthetic_two_body.skeleton", build())
    back = read_ntu(out)
    print(f"wrote {out} ({out.stat().st_size} bytes, {len(back.frames)} frames, bodies {back.body_ids})")
