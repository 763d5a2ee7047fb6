"""``python -m kinect_retarget demo --quick`` end to end in a real subprocess: every output is there and right."""

from __future__ import annotations

import json
import struct
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.conftest import REPO  # noqa: E402

OUTPUTS = {  # file: smallest believable size in bytes
    "demo.blend": 50_000, "demo.bvh": 20_000, "demo.fbx": 50_000, "demo.glb": 20_000, "demo.mp4": 5_000,
    "demo_contact.png": 20_000, "demo_summary.json": 500, "captured_real.krec": 10_000,
    "captured_sim.krec": 10_000, "simulated_cmu_take.krec": 10_000, "simulated_cmu_take.truth.npz": 1_000,
}


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    proc = subprocess.run([sys.executable, "-m", "kinect_retarget", "demo", "--quick", "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, f"demo exited {proc.returncode}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return out, proc.stdout


def test_every_output_is_there_and_not_trivial(demo_run):
    out, _ = demo_run
    for name, smallest in OUTPUTS.items():
        path = out / name
        assert path.is_file(), f"{name} missing"
        assert path.stat().st_size >= smallest, f"{name} is only {path.stat().st_size} bytes"


def test_summary_says_which_take_is_which_and_the_figures(demo_run):
    out, stdout = demo_run
    assert "REAL Kinect" in stdout and "SIMULATED Kinect" in stdout
    assert "filter ON" in stdout and "filter OFF" in stdout
    summary = json.loads((out / "demo_summary.json").read_text(encoding="utf-8"))
    real, sim = summary["captures"]
    for cap in (real, sim):
        assert cap["frames_received"] == cap["frames_recorded"] > 30
        assert 0 < cap["poses"] <= cap["frames_received"]  # posed live, at most once per frame (rates: no asserts)
        assert cap["fps_posed"] > 0
    contents = summary["simulated"]
    assert contents["turn_deg"] > 300 and contents["jumps"] and contents["squats"]
    figures = summary["filter"]["sim"]
    assert figures["truth_range_deg"] > 300  # the quick cut still holds most of the full turn
    assert figures["on"]["p95"] < figures["off"]["p95"]  # the turning filter is what keeps the facing


def test_files_are_what_their_names_say(demo_run):
    out, _ = demo_run
    assert (out / "demo.glb").read_bytes()[:4] == b"glTF"
    assert (out / "demo.fbx").read_bytes()[:18] == b"Kaydara FBX Binary"
    assert (out / "demo.bvh").read_text(encoding="utf-8").startswith("HIERARCHY")
    assert (out / "demo.mp4").read_bytes()[4:8] == b"ftyp"
    png = (out / "demo_contact.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", png[16:24])
    assert width > 4 * 160 and height > 3 * 120  # 4 × 3 tiles of the quick 160 × 120 render


def test_contact_sheet_shows_character_and_coloured_skeleton(demo_run):
    """Every tile of the 4 × 3 sheet shows the grey character beside the coloured raw skeleton."""
    out, _ = demo_run
    img = bpy.data.images.load(str(out / "demo_contact.png"))
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    rgb = px.reshape(h, w, 4)[::-1, :, :3]
    red = (rgb[..., 0] > 0.6) & (rgb[..., 1] < 0.4) & (rgb[..., 2] < 0.4)
    blue = (rgb[..., 2] > 0.6) & (rgb[..., 0] < 0.4)
    grey = (np.abs(rgb[..., 0] - rgb[..., 2]) < 0.06) & (rgb.mean(-1) > 0.45) & (rgb.mean(-1) < 0.95)
    rows, cols = 3, 4
    for r in range(rows):
        for c in range(cols):
            tile = (slice(r * h // rows, (r + 1) * h // rows), slice(c * w // cols, (c + 1) * w // cols))
            # A side-on performer hides one side, so a tile needs only one of the two limb colours.
            for what, mask in (("skeleton (red or blue)", red | blue), ("grey (character)", grey)):
                assert mask[tile].sum() >= 15, f"tile {r},{c} of the contact sheet shows almost no {what} pixels"
    for what, mask in (("red (right limbs)", red), ("blue (left limbs)", blue)):
        assert mask.sum() >= 15 * rows * cols / 2, f"the contact sheet shows almost no {what} pixels"


def test_video_has_every_preview_frame(demo_run):
    out, _ = demo_run
    rendered = len(list((out / "preview_frames").glob("frame_*.png")))
    clip = bpy.data.movieclips.load(str(out / "demo.mp4"))
    assert clip.size[0] == 160 and clip.size[1] == 120
    assert clip.frame_duration == rendered > 20


def test_demo_blend_holds_both_baked_takes(demo_run):
    out, _ = demo_run
    bpy.ops.wm.open_mainfile(filepath=str(out / "demo.blend"))
    arm = bpy.data.objects["Mannequin"]  # the character the add-on ships (kinect_retarget/data/mannequin.blend)
    names = {a.name for a in bpy.data.actions}
    assert {"demo_real", "demo_sim"} <= names
    assert arm.animation_data.action.name == "demo_sim"
    assert any(s.action.name == "demo_real" for t in arm.animation_data.nla_tracks for s in t.strips)


def test_bad_speed_is_refused_with_exit_2(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "kinect_retarget", "demo", "--speed", "0", "--out", str(tmp_path)],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "--speed" in proc.stderr and "Traceback" not in proc.stderr
