"""The demo's preview: Workbench renders of the character beside the raw captured skeleton; video, contact sheet.

The live overlay is drawn with ``gpu`` and never appears in a render, so the
raw skeleton is real geometry here: three curve objects (left limbs blue,
right limbs red, spine and head yellow; one two-point poly spline per Kinect
bone, bevelled), re-shaped from the recorded take for every rendered frame.
Inferred joints are drawn thinner and lost ones not at all. The skeleton's
pelvis stands ``SKELETON_OFFSET_M`` to the character's right (screen right),
re-placed horizontally every frame (heights are the captured ones), and the
camera follows the pair.

Frames are rendered one by one to PNG (Workbench, CPU), then encoded by
Blender's own FFmpeg through the sequencer into ``demo.mp4``; the contact
sheet is assembled from a dozen of the same PNGs with numpy.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
from pathlib import Path

import bpy
import numpy as np

from kinect_retarget.core.skeleton import CANONICAL, J, Take
from kinect_retarget.errors import RigError
from kinect_retarget.io.krec import read_krec
from kinect_retarget.blender.rig import anim

SKELETON_OFFSET_M = 1.25
CAMERA_DISTANCE_M = 4.6
CAMERA_HEIGHT_M = 1.1
BONE_RADIUS_M = 0.022  # at 320 pixels wide
SHEET_COLUMNS = 4
SHEET_FRAMES = 12
SHEET_REAL_FRAMES = 4
COLOURS = {"left": (0.15, 0.45, 1.0, 1.0), "right": (1.0, 0.25, 0.15, 1.0), "centre": (1.0, 0.85, 0.1, 1.0),
           "character": (0.75, 0.75, 0.78, 1.0), "floor": (0.32, 0.33, 0.36, 1.0), "text": (1.0, 1.0, 1.0, 1.0)}
SEGMENTS = [(j, p) for j, p in enumerate(CANONICAL.parents) if p >= 0]


def _side(joint: int) -> str:
    name = CANONICAL.joints[joint]
    return "left" if "Left" in name else "right" if "Right" in name else "centre"


@contextlib.contextmanager
def quiet_stdout():
    """Silence Blender's own per-frame render chatter (printed from C, so at the file-descriptor level)."""
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # pytest's capture has no real descriptor
        yield
        return
    saved = os.dup(fd)
    with open(os.devnull, "wb") as devnull:
        os.dup2(devnull.fileno(), fd)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, fd)
        os.close(saved)


# ---------------------------------------------------------------- scene set-up


class PreviewScene:
    """Workbench settings, camera, floor, skeleton curves and a caption, added to the current scene."""

    def __init__(self, character: bpy.types.Object, *, width: int, height: int):
        self.scene = scene = bpy.context.scene
        self.character = character
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.render.resolution_x, scene.render.resolution_y = width, height
        scene.render.resolution_percentage = 100
        scene.render.film_transparent = False
        scene.render.image_settings.file_format = "PNG"
        scene.render.image_settings.color_mode = "RGB"
        scene.display.render_aa = "FXAA"
        shading = scene.display.shading
        shading.light = "STUDIO"
        shading.color_type = "OBJECT"
        shading.show_shadows = False
        shading.show_cavity = False
        if scene.world is None:
            scene.world = bpy.data.worlds.new("demo_world")
        scene.world.color = (0.06, 0.07, 0.09)
        for child in character.children:
            child.color = COLOURS["character"]
        self.collection = bpy.data.collections.new("demo_preview")
        scene.collection.children.link(self.collection)
        self.camera = self._camera()
        self._floor()
        # Bones keep about the same width in pixels at any render size.
        self.bone_radius = BONE_RADIUS_M * 320.0 / width
        self.curves = {side: self._skeleton_curve(side) for side in ("left", "right", "centre")}
        self.caption = self._caption()

    def _link(self, obj):
        self.collection.objects.link(obj)
        return obj

    def _camera(self):
        data = bpy.data.cameras.new("demo_camera")
        data.lens = 35.0
        cam = self._link(bpy.data.objects.new("demo_camera", data))
        cam.rotation_euler = (np.radians(86.0), 0.0, 0.0)  # looking along +Y, a little down: the character's front
        self.scene.camera = cam
        return cam

    def _floor(self):
        mesh = bpy.data.meshes.new("demo_floor")
        s = 30.0
        mesh.from_pydata([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)], [], [(0, 1, 2, 3)])
        floor = self._link(bpy.data.objects.new("demo_floor", mesh))
        floor.color = COLOURS["floor"]

    def _skeleton_curve(self, side: str):
        data = bpy.data.curves.new(f"raw_skeleton_{side}", "CURVE")
        data.dimensions = "3D"
        data.bevel_depth = self.bone_radius
        data.bevel_resolution = 2
        data.use_fill_caps = True
        segs = [s for s in SEGMENTS if _side(s[0]) == side]
        for _ in segs:
            spline = data.splines.new("POLY")
            spline.points.add(1)
        obj = self._link(bpy.data.objects.new(f"raw_skeleton_{side}", data))
        obj.color = COLOURS[side]
        obj["segments"] = [int(v) for seg in segs for v in seg]
        return obj

    def _caption(self):
        data = bpy.data.curves.new("demo_caption", "FONT")
        data.size = 0.1
        text = self._link(bpy.data.objects.new("demo_caption", data))
        text.color = COLOURS["text"]
        text.parent = self.camera
        text.location = (-1.42, 0.98, -3.0)  # camera space: top-left of the view at 3 m
        return text

    # ---------------------------------------------------------------- per frame

    def pose_skeleton(self, joints: np.ndarray, states: np.ndarray) -> None:
        """Re-shape the skeleton curves to ``joints (25, 3)`` world metres with ``states (25,)``."""
        for obj in self.curves.values():
            segs = np.asarray(obj["segments"], dtype=int).reshape(-1, 2)
            for spline, (child, parent) in zip(obj.data.splines, segs):
                for point, j in zip(spline.points, (parent, child)):
                    p = joints[j]
                    ok = np.isfinite(p).all() and states[j] > 0 and np.isfinite(joints[parent]).all() \
                        and np.isfinite(joints[child]).all() and states[child] > 0 and states[parent] > 0
                    point.co = (*(p if ok else (0.0, 0.0, 0.0)), 1.0)
                    point.radius = (1.0 if states[j] >= 2 else 0.5) if ok else 0.0

    def frame_camera(self, character_pelvis: np.ndarray) -> None:
        """Aim at the middle of the character and its skeleton."""
        x = character_pelvis[0] + SKELETON_OFFSET_M / 2
        self.camera.location = (x, character_pelvis[1] - CAMERA_DISTANCE_M, CAMERA_HEIGHT_M)

    def render(self, path: Path) -> Path:
        self.scene.render.filepath = str(path)
        with quiet_stdout():
            bpy.ops.render.render(write_still=True)
        if not path.is_file():
            raise RigError(f"the preview render did not write {path}")
        return path


# ---------------------------------------------------------------- raw skeleton tracks


def raw_world_track(take: Take) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(times (F,), joints (F, 25, 3) Blender world metres, states (F, 25))`` of the take's first body.

    Camera → world as the live session does it, then lifted so the lowest
    foot's 2nd-percentile height is the floor (the real takes have no floor plane).
    """
    from kinect_retarget.blender.capture.session import camera_pose_for

    t, p, s = take.arrays(take.body_ids[0])
    world, states = camera_pose_for(take.header).apply(p, s)
    feet = world[:, [J["FootLeft"], J["FootRight"], J["AnkleLeft"], J["AnkleRight"]], 2]
    floor = np.nanpercentile(feet, 2) if np.isfinite(feet).any() else 0.0
    world = world.copy()
    world[..., 2] -= floor
    return t, world, states


def _character_pelvis(obj) -> np.ndarray:
    """World position of the character's hips bone (first pose bone) as evaluated now."""
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    hips = ev.pose.bones[0]
    m = np.array(ev.matrix_world)
    return m[:3, :3] @ np.array(hips.head) + m[:3, 3]


# ---------------------------------------------------------------- video and contact sheet


def encode_video(frames: list[Path], path: Path, fps: int) -> Path:
    """PNG ``frames`` → H.264 MP4 at ``fps`` with Blender's own FFmpeg (the sequencer, in a scratch scene)."""
    main = bpy.context.window.scene if bpy.context.window else bpy.context.scene
    scene = bpy.data.scenes.new("demo_video")
    try:
        first = bpy.data.images.load(str(frames[0]))
        w, h = first.size
        bpy.data.images.remove(first)
        scene.render.resolution_x, scene.render.resolution_y = w, h
        scene.render.resolution_percentage = 100
        scene.render.fps, scene.render.fps_base = fps, 1.0
        ed = scene.sequence_editor_create()
        strips = ed.strips if hasattr(ed, "strips") else ed.sequences
        strip = strips.new_image("frames", str(frames[0]), 1, 1)
        for f in frames[1:]:
            strip.elements.append(f.name)
        scene.frame_start, scene.frame_end = 1, len(frames)
        settings = scene.render.image_settings
        if hasattr(settings, "media_type"):
            settings.media_type = "VIDEO"  # Blender 5.0: movies are a media type of their own
        settings.file_format = "FFMPEG"
        scene.render.ffmpeg.format = "MPEG4"
        scene.render.ffmpeg.codec = "H264"
        scene.render.ffmpeg.constant_rate_factor = "MEDIUM"
        tmp = path.parent / "_video"
        tmp.mkdir(exist_ok=True)
        scene.render.filepath = str(tmp / "demo_")
        with quiet_stdout():
            bpy.ops.render.render(animation=True, scene=scene.name)
        made = sorted(tmp.glob("demo_*.mp4"))
        if not made:
            raise RigError(f"Blender's FFmpeg wrote no video into {tmp}")
        shutil.move(str(made[-1]), path)
        shutil.rmtree(tmp, ignore_errors=True)
    finally:
        bpy.data.scenes.remove(scene)
        if bpy.context.window:
            bpy.context.window.scene = main
    return path


def contact_sheet(frames: list[Path], path: Path, columns: int = SHEET_COLUMNS, gap: int = 4) -> Path:
    """Tile ``frames`` (same-size PNGs) ``columns`` wide into one PNG at ``path``."""
    pixels = []
    for f in frames:
        img = bpy.data.images.load(str(f))
        w, h = img.size
        buf = np.empty(w * h * 4, dtype=np.float32)
        img.pixels.foreach_get(buf)
        pixels.append(buf.reshape(h, w, 4)[::-1])  # Blender stores rows bottom-up
        bpy.data.images.remove(img)
    rows = -(-len(pixels) // columns)
    sheet = np.ones((rows * h + (rows + 1) * gap, columns * w + (columns + 1) * gap, 4), dtype=np.float32)
    for k, px in enumerate(pixels):
        r, c = divmod(k, columns)
        y, x = gap + r * (h + gap), gap + c * (w + gap)
        sheet[y:y + h, x:x + w] = px
    H, W = sheet.shape[:2]
    img = bpy.data.images.new("demo_contact", W, H, alpha=False)
    img.pixels.foreach_set(sheet[::-1].ravel())
    img.filepath_raw = str(path)
    img.file_format = "PNG"
    img.save()
    bpy.data.images.remove(img)
    if not path.is_file():
        raise RigError(f"the contact sheet was not written to {path}")
    return path


# ---------------------------------------------------------------- the preview


def render_preview(character, segments, out_dir: Path, *, quick: bool = False) -> dict[str, Path]:
    """Render each ``(label, recorded take path, Action)`` segment in turn; ``{"mp4", "contact", "frames"}``.

    Every ``step``-th scene frame is rendered (every 2nd: 15 fps video; every
    4th with ``quick``, at a quarter of the size).
    """
    width, height = (160, 120) if quick else (320, 240)
    step = 4 if quick else 2
    scene = bpy.context.scene
    fps = scene.render.fps / scene.render.fps_base
    saved_action = anim.active(character)
    preview = PreviewScene(character, width=width, height=height)
    frame_dir = out_dir / "preview_frames"
    shutil.rmtree(frame_dir, ignore_errors=True)
    frame_dir.mkdir(parents=True)
    rendered: list[tuple[int, Path]] = []  # (segment index, png)
    try:
        for k, (label, take_path, action) in enumerate(segments):
            anim.assign(character, action, anim.slot_for(action, character))
            t, joints, states = raw_world_track(read_krec(take_path))
            start, end = (int(round(v)) for v in action.frame_range)
            offset = None
            for f in range(start, end + 1, step):
                scene.frame_set(f)
                i = int(np.clip(np.searchsorted(t, t[0] + (f - start) / fps), 0, len(t) - 1))
                pelvis = _character_pelvis(character)
                raw_pelvis = joints[i, J["SpineBase"]]
                if np.isfinite(raw_pelvis).all() or offset is None:
                    # Beside the character, frame by frame (horizontally): its root motion is scaled to the
                    # character's size, so a fixed offset would let the two drift apart over a 3 m walk.
                    offset = np.array([pelvis[0] - raw_pelvis[0] + SKELETON_OFFSET_M, pelvis[1] - raw_pelvis[1], 0.0])
                    offset = np.nan_to_num(offset)
                preview.pose_skeleton(joints[i] + offset, states[i])
                preview.frame_camera(pelvis)
                preview.caption.data.body = f"{label}\nt = {t[i] - t[0]:4.1f} s    character  |  raw Kinect skeleton"
                rendered.append((k, preview.render(frame_dir / f"frame_{len(rendered):04d}.png")))
    finally:
        if saved_action[0] is not None:
            anim.assign(character, *saved_action)
    mp4 = encode_video([p for _, p in rendered], out_dir / "demo.mp4", fps=int(round(fps / step)))
    picks = _sheet_picks(rendered)
    sheet = contact_sheet(picks, out_dir / "demo_contact.png")
    return {"mp4": mp4, "contact": sheet, "frames": frame_dir}


def _sheet_picks(rendered: list[tuple[int, Path]]) -> list[Path]:
    """``SHEET_REAL_FRAMES`` evenly spread frames of the first segment, the rest of ``SHEET_FRAMES`` from the others."""
    first = [p for k, p in rendered if k == 0]
    rest = [p for k, p in rendered if k != 0]
    n_first = min(SHEET_REAL_FRAMES, len(first))
    n_rest = min(SHEET_FRAMES - n_first, len(rest))

    def spread(items, n):
        return [items[int(i)] for i in np.linspace(0, len(items) - 1, n)] if n else []

    return spread(first, n_first) + spread(rest, n_rest)


__all__ = ["PreviewScene", "render_preview", "raw_world_track", "encode_video", "contact_sheet"]
