"""The floor from the feet when the sensor folds the legs up: a real take whose first frames have 'tracked'
ankles above the pelvis (performer too close) and whose later legs are only inferred (docs/DESIGN.md#camera-pose).

Before, the floor was the 5th percentile of the *tracked* feet alone: here those are the folded ones, so the
floor sat 0.2 m under the pelvis and a character baked on it crouched with its feet half a metre under the floor.
"""

from __future__ import annotations

import numpy as np

from kinect_retarget.core.coords import take_camera_pose
from kinect_retarget.core.skeleton import J
from kinect_retarget.io import read_take
from tests.conftest import SAMPLES

TAKE = SAMPLES / "labanotation" / "KinectReader_Data_joints.csv"


def _world(take):
    pose = take_camera_pose(take)
    _t, p, s = take.arrays(take.body_ids[0])
    return pose.apply(p, s)[0], s


def test_folded_tracked_feet_do_not_set_the_floor():
    take = read_take(TAKE)
    _t, p, s = take.arrays(take.body_ids[0])
    # The failure mode is in the take: tracked ankles up at the pelvis in the first frames, inferred after.
    ank = [J["AnkleLeft"], J["AnkleRight"]]
    early_up = (p[:25, ank, 1] > p[:25, J["SpineBase"], 1][:, None] - 0.2) & (s[:25, ank] == 2)
    assert early_up.any()
    assert (s[30:, ank] == 2).mean() < 0.2
    world, _ = _world(take)
    pelvis = world[:, J["SpineBase"], 2]
    low_ankle = np.nanmin(world[30:, ank, 2], axis=1)
    assert 0.65 <= np.nanmedian(pelvis) <= 1.05, np.nanmedian(pelvis)
    assert abs(np.nanmedian(low_ankle) - 0.08) <= 0.1, np.nanmedian(low_ankle)


def test_floor_unchanged_where_tracked_feet_are_plausible():
    """A clean take's floor: its tracked feet all lie well below the pelvis, so nothing is left out."""
    take = read_take(SAMPLES / "labanotation" / "Ges01_wavehand.csv")
    world, s = _world(take)
    feet = [J["FootLeft"], J["FootRight"], J["AnkleLeft"], J["AnkleRight"]]
    z = world[:, feet, 2][s[:, feet] == 2]
    assert abs(np.percentile(z, 5)) < 1e-9
