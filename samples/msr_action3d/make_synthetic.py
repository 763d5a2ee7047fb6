"""Writes samples/msr_action3d/a01_s99_e01_skeleton3D.txt: a synthetic file in the MSR Action3D layout.

No MSR data in it: the body is the bundled Labanotation take Ges01_wavehand
(real Kinect v2 poses, MIT licence), every second frame (30 → 15 fps) of its
first 4 s, the 20 Kinect v1 joints written in MSR's line order
(``io.msr_action3d.MSR_ORDER``) as ``x y z confidence`` with six decimals.
Confidence is 1 where the joint was tracked, 0.5 where inferred; the spine,
hip-centre and foot lines get 0 as the real files almost always have, and
frames 10-11 are all zeros (no body), as some real files have. Run from the
repository root:

    python samples/msr_action3d/make_synthetic.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from kinect_retarget.core.skeleton import J  # noqa: E402  (path set above)
from kinect_retarget.io.labanotation import read_labanotation_csv  # noqa: E402
from kinect_retarget.io.msr_action3d import MSR_ORDER  # noqa: E402

OUT = HERE / "a01_s99_e01_skeleton3D.txt"
FRAMES = 30
EMPTY = (10, 11)
ZERO_CONFIDENCE = ("ShoulderCenter", "Spine", "HipCenter", "FootLeft", "FootRight")
V1_TO_V2 = {"HipCenter": "SpineBase", "Spine": "SpineMid", "ShoulderCenter": "SpineShoulder"}


def main() -> None:
    take = read_labanotation_csv(HERE.parent / "labanotation" / "Ges01_wavehand.csv")
    lines = []
    for i in range(FRAMES):
        body = take.frames[2 * i].bodies[0]
        for name in MSR_ORDER:
            j = J[V1_TO_V2.get(name, name)]
            if i in EMPTY:
                lines.append("0.000000 0.000000 0.000000 0.000000")
                continue
            x, y, z = body.positions[j]
            conf = 0.0 if name in ZERO_CONFIDENCE else (1.0 if body.states[j] == 2 else 0.5)
            lines.append(f"{x:.6f} {y:.6f} {z:.6f} {conf:.6f}")
    OUT.write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT} ({FRAMES} frames, {len(lines)} lines)")


if __name__ == "__main__":
    main()
