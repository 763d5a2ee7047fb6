"""Root motion under tracking faults: a baked Hips trajectory against the truth's (bpy-free).

The bounds a character must keep are ``core.rootbounds`` (one checker for every take, real or
simulated); this module scores what only a simulated take has, a truth: ``hips_error`` against the
truth's Hips, ``normalised`` to bring a bake to the truth's σ first ("after σ": the trajectory's
shape, with σ's own accuracy reported apart), and ``passes`` for the done-when of a fault take. The
rows are made by ``kinect_retarget.cli.eval_root.score_bake`` (needs bpy).
"""

from __future__ import annotations

import numpy as np

MAX_MEDIAN_M = 0.05
MAX_P95_M = 0.15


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
    """Done-when of a fault take: Hips error median ≤ 5 cm, p95 ≤ 15 cm (after σ), and no frame outside
    the bounds (``bad_frames`` of ``core.rootbounds.check_root``)."""
    return bool(row.get("median_m", np.inf) <= MAX_MEDIAN_M and row.get("p95_m", np.inf) <= MAX_P95_M
                and row.get("bad_frames", 1) == 0)


__all__ = ["hips_error", "normalised", "passes", "MAX_MEDIAN_M", "MAX_P95_M"]
