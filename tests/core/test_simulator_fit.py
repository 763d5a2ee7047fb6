"""The simulator's frozen noise model is what fit_noise_model gives on the committed real takes, and stays frozen."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core import simulator as sim
from kinect_retarget.core.skeleton import TRACKED, Body, Frame, Take, TakeHeader
from kinect_retarget.errors import ConfigError
from kinect_retarget.io.keraal import read_keraal_kinect
from kinect_retarget.io.labanotation import read_labanotation_csv
from tests.conftest import REPO


def _fit_takes() -> list[Take]:
    takes = []
    for rel in sim.FIT_SOURCES:
        path = REPO / rel
        takes.append(read_labanotation_csv(path) if path.suffix == ".csv" else read_keraal_kinect(path))
    return takes


def test_frozen_noise_model_is_the_fit_of_the_committed_real_takes():
    fit = sim.fit_noise_model(_fit_takes())
    frozen = sim.NOISE_MODEL
    assert fit["window_frames"] == frozen["window_frames"] == 30
    assert fit["reference_depth_m"] == pytest.approx(frozen["reference_depth_m"], abs=1e-4)
    for key in ("sigma_m", "rho", "inferred_enter", "inferred_stay"):
        np.testing.assert_allclose(fit[key], frozen[key], rtol=1e-3, atol=1e-9, err_msg=key)
    assert fit["still_windows"] == frozen["still_windows"]
    assert fit["lost_enter"] == pytest.approx(frozen["lost_enter"], rel=1e-3)
    assert fit["lost_stay"] == pytest.approx(frozen["lost_stay"], abs=1e-9)
    assert fit["takes_for_states"] == frozen["takes_for_states"]
    # The literal in the module is exactly what format_noise_model prints for this fit.
    source = (REPO / "kinect_retarget" / "core" / "simulator.py").read_text()
    assert sim.format_noise_model(fit) in source


def test_fitted_numbers_are_of_kinect_magnitude():
    sigma = np.array(sim.NOISE_MODEL["sigma_m"])
    assert sigma.shape == (25, 3)
    assert 0.0005 < np.median(sigma) < 0.01  # millimetres, not centimetres, at 2.7 m standing still
    rho = np.array(sim.NOISE_MODEL["rho"])
    assert ((rho >= 0) & (rho <= sim.RHO_MAX)).all()
    assert 0.0 < sim.NOISE_MODEL["lost_enter"] < 0.05
    assert sum(sim.NOISE_MODEL["still_windows"]) > 300


def test_benchmark_constants_are_frozen():
    """Changing any of these changes the benchmark (docs/EVALUATION.md): bump SIMULATOR_VERSION and say so in the docs."""
    assert sim.SIMULATOR_VERSION == 1
    assert sim.FIT_DATE == "2026-12-13"
    assert sim.SWAP_ANGLE_RANGE_DEG == (70.0, 110.0)
    assert (sim.SWAP_HYSTERESIS_DEG, sim.COLLAPSE_START_DEG) == (15.0, 45.0)
    assert (sim.COLLAPSE_DEPTH_PULL, sim.COLLAPSE_IMAGE_PULL, sim.COLLAPSE_DEPTH_NOISE_M) == (0.85, 0.3, 0.06)
    assert (sim.COLLAPSE_NOISE_RHO, sim.INFERRED_PERSISTENCE_RHO) == (0.9, 0.8)
    assert (sim.CONTACT_HEIGHT_M, sim.CONTACT_SPEED_M_S) == (0.05, 0.4)
    assert (sim.STILL_WINDOW_S, sim.STILL_SMOOTH_FRAMES, sim.STILL_MAX_RANGE_M, sim.RHO_MAX) == (1.0, 9, 0.02, 0.95)


def _camera_take(positions: np.ndarray, fps: float = 30.0) -> Take:
    header = TakeHeader(joint_set="kinect_v2", fps=fps, source="synthetic", space="kinect_camera")
    st = np.full(25, TRACKED, dtype=np.int8)
    return Take(header, [Frame(t=i / fps, seq=i, bodies=[Body("0", p, st.copy())]) for i, p in enumerate(positions)])


def test_fit_recovers_known_white_noise(rng):
    base = np.zeros((25, 3)) + np.array([0.0, 0.0, 2.5])
    noise = rng.normal(0.0, 0.004, (3000, 25, 3))
    fit = sim.fit_noise_model([_camera_take(base + noise)])
    assert np.median(fit["sigma_m"]) == pytest.approx(0.004, rel=0.05)
    assert np.median(fit["rho"]) < 0.05
    assert fit["lost_enter"] == 0.0 and fit["takes_for_lost_frames"] == []  # a synthetic clock tells nothing


def test_fit_refuses_moving_world_space_and_empty_input(rng):
    with pytest.raises(ConfigError):
        sim.fit_noise_model([])
    moving = np.cumsum(rng.normal(0.0, 0.05, (200, 25, 3)), axis=0)
    with pytest.raises(ConfigError, match="no still stretch"):
        sim.fit_noise_model([_camera_take(moving)])
    nothing = _camera_take(np.full((90, 25, 3), np.nan))
    with pytest.raises(ConfigError, match="no still stretch"):
        sim.fit_noise_model([nothing, _camera_take(np.zeros((5, 25, 3)))])
    world = _camera_take(np.zeros((60, 25, 3)))
    world.header.space = "blender_world"
    with pytest.raises(ConfigError, match="camera-space"):
        sim.fit_noise_model([world])
