"""Root motion under tracking faults: the Hips against the truth and the bounds a character must keep (bpy-free).

``root_bounds`` checks a baked Hips trajectory against the bounds of docs/EVALUATION.md "Root
motion under tracking faults":

* the Hips between a full crouch (unless the input pelvis after σ is that low — lying down — within
  ``LAG_FRAMES``, the jitter smoother's lag) and ``MAX_HIPS_RATIO`` × the character's standing hip height;
* no jump over ``MAX_JUMP_M`` between consecutive frames unless the input pelvis moved as far × σ;
* the feet never more than ``MAX_SINK_M`` under the floor.

``hips_error`` scores a Hips trajectory against the truth's; ``normalised`` first brings a bake to
the truth's σ ("after σ": the trajectory's shape, with σ's own accuracy reported apart). The eval
section that bakes the takes and their truth is ``kinect_retarget.cli.eval_faults`` (needs bpy).
"""

from __future__ import annotations

import numpy as np


MAX_HIPS_RATIO = 1.7
MAX_JUMP_M = 0.5
MAX_SINK_M = 0.02
LAG_FRAMES = 5


def root_bounds(hips: np.ndarray, feet_z: np.ndarray, input_pelvis: np.ndarray, *, sigma: float,
                standing_hip_z: float, crouch_z: float, floor_z: float) -> dict:
    """Worst values of the bounds over a baked take.

    ``hips (F, 3)`` world Hips head (NaN where absent), ``feet_z (F,)`` lowest foot/toe point,
    ``input_pelvis (F, 3)`` the captured pelvis (world), ``sigma`` the bake's σ,
    ``standing_hip_z`` the character's rest Hips height above ``floor_z``, ``crouch_z`` the lowest
    Hips height of a full crouch (world). Returns the lowest Hips over the crouch bound
    (``crouch_margin_m``, < 0 is a violation), the highest Hips over the standing height
    (``max_hips_ratio``), the worst jump beyond what the input allows (``jump_excess_m``, > 0 is a
    violation), the lowest foot (``min_foot_m`` above the floor) and ``frames_out`` (frames breaking any).
    """
    hips = np.asarray(hips, dtype=np.float64)
    present = np.isfinite(hips).all(-1)
    pel = np.asarray(input_pelvis, dtype=np.float64)
    z = np.where(np.isfinite(pel[:, 2]), pel[:, 2], np.inf)
    # "That low" within LAG_FRAMES either side: the jitter smoother may trail the input by a few frames.
    padded = np.concatenate([np.full(LAG_FRAMES, np.inf), z, np.full(LAG_FRAMES, np.inf)])
    window = np.lib.stride_tricks.sliding_window_view(padded, 2 * LAG_FRAMES + 1).min(-1)
    lying = floor_z + sigma * window
    low = np.minimum(crouch_z, lying)
    margin = np.where(present, hips[:, 2] - low, np.inf)
    ratio = np.where(present, (hips[:, 2] - floor_z) / max(standing_hip_z, 1e-6), -np.inf)
    step = np.linalg.norm(np.diff(hips, axis=0), axis=-1)
    moved = np.linalg.norm(np.diff(pel, axis=0), axis=-1) * sigma
    allowed = np.maximum(MAX_JUMP_M, np.where(np.isfinite(moved), moved + 0.05, MAX_JUMP_M))
    excess = np.where(np.isfinite(step), step - allowed, -np.inf)
    feet = np.where(np.isfinite(feet_z), np.asarray(feet_z) - floor_z, np.inf)
    out_frame = (margin < -0.01) | (ratio > MAX_HIPS_RATIO) | (feet < -MAX_SINK_M)
    out_frame[1:] |= excess > 0.0
    return {
        "crouch_margin_m": float(margin.min()) if present.any() else float("nan"),
        "max_hips_ratio": float(ratio.max()) if present.any() else float("nan"),
        "jump_excess_m": float(excess.max()) if len(excess) else float("nan"),
        "max_step_m": float(np.nanmax(step)) if np.isfinite(step).any() else float("nan"),
        "min_foot_m": float(feet.min()) if np.isfinite(feet).any() else float("nan"),
        "frames_out": int(out_frame.sum()),
        "frames": int(present.sum()),
    }


def hips_error(hips: np.ndarray, truth: np.ndarray) -> dict:
    """Median and 95th percentile (metres) of |baked Hips − true Hips| over frames with both."""
    d = np.linalg.norm(np.asarray(hips) - np.asarray(truth), axis=-1)
    d = d[np.isfinite(d)]
    if not len(d):
        return {"median_m": float("nan"), "p95_m": float("nan"), "scored": 0}
    return {"median_m": float(np.median(d)), "p95_m": float(np.percentile(d, 95)), "scored": int(len(d))}


def normalised(hips: np.ndarray, sigma: float, sigma_ref: float, anchor: np.ndarray) -> np.ndarray:
    """``hips (F, 3)`` re-scaled from σ to ``sigma_ref`` about ``anchor (3,)`` (the rest Hips: root motion
    puts the standing performer there whatever σ), so that two bakes are compared after σ."""
    return anchor + (np.asarray(hips) - anchor) * (sigma_ref / sigma)


def passes(row: dict) -> bool:
    """Done-when of a fault take: Hips error median ≤ 5 cm, p95 ≤ 15 cm, no frame outside the bounds."""
    return bool(row.get("median_m", np.inf) <= 0.05 and row.get("p95_m", np.inf) <= 0.15
                and row.get("frames_out", 1) == 0)


__all__ = ["root_bounds", "hips_error", "normalised", "passes", "MAX_HIPS_RATIO", "MAX_JUMP_M",
           "MAX_SINK_M"]
