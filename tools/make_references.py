"""Make the bundled coach references (kinect_retarget/models/references/*.npz) from committed takes.

Run with a venv Python: ``python tools/make_references.py``. Each reference is
one repetition: the CMU 13_29 stretches are mocap ground truth (what a
trainer demonstrates); the KERAAL ones are the real Kinect takes, whole.
"""

from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from kinect_retarget.core import coach  # noqa: E402
from kinect_retarget.evaluation.coach_eval import EXERCISES  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.manifest import world_arrays  # noqa: E402

SAMPLES = REPO / "samples"
OUT = REPO / "kinect_retarget" / "models" / "references"


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    t, p, _ = world_arrays(read_take(SAMPLES / "bvh" / "CMU_13_29.bvh"))
    for name, ex in EXERCISES.items():
        ref = coach.make_reference(name, t, p, *ex["reference"], swaps=False)  # mocap: true labels
        print(ref.save(OUT / f"{name}.npz"), ref.length, "samples")
    for code, name in (("CTK", "keraal_ctk"), ("ELK", "keraal_elk"), ("RTK", "keraal_rtk")):
        take = read_take(SAMPLES / "keraal" / f"G3-Kinect-{code}-P1T1-Unknown-C-0.txt")
        tk, pk, sk = world_arrays(take)
        ref = coach.make_reference(name, tk, pk, 0.3, float(tk[-1]) - 0.3, states=sk,
                                   swaps=take.header.swaps_when_back_facing)
        print(ref.save(OUT / f"{name}.npz"), ref.length, "samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())
