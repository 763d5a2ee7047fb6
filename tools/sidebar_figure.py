"""Draw the real sidebar panels (headless, through the layout recorder) as an SVG figure for the README.

Run with a bpy venv: ``python tools/sidebar_figure.py docs/images/sidebar.svg``. Every line of the
figure is a call the panels' own ``draw()`` made, so the picture cannot drift from the add-on.
"""

from __future__ import annotations

import html
import sys
from pathlib import Path
from types import SimpleNamespace

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import bpy  # noqa: E402

import kinect_retarget  # noqa: E402
from kinect_retarget.blender.ui import panels  # noqa: E402
from kinect_retarget.blender.ui import panels_live  # noqa: E402
from tests.blender.layout_recorder import RecordingLayout, outline_text  # noqa: E402


def outline() -> list[tuple[str, str]]:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    kinect_retarget.register()
    try:
        arm = bpy.data.objects.new("Character", bpy.data.armatures.new("Character"))
        bpy.context.scene.collection.objects.link(arm)
        bpy.ops.kinect.slot_add()
        bpy.context.scene.kinect.slots[0].armature = arm
        out = []
        for cls in (*panels.classes, *panels_live.classes):
            if issubclass(cls, bpy.types.Panel):
                rec: list = []
                cls.draw(SimpleNamespace(layout=RecordingLayout(outline=rec)), bpy.context)
                out.append((cls.bl_label, outline_text(rec)))
        return out
    finally:
        kinect_retarget.unregister()


def svg(panels_text: list[tuple[str, str]]) -> str:
    lines: list[tuple[str, bool]] = []
    for label, text in panels_text:
        lines.append((f"▾ {label}", True))
        lines += [("  " + ln, False) for ln in text.splitlines() if ln.strip()]
    width, step = 720, 15
    body = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{step * len(lines) + 20}" '
            'font-family="DejaVu Sans Mono, monospace" font-size="11">',
            f'<rect width="{width}" height="{step * len(lines) + 20}" fill="#303030"/>']
    for k, (text, head) in enumerate(lines):
        colour = "#ffffff" if head else "#d0d0d0"
        weight = ' font-weight="bold"' if head else ""
        body.append(f'<text x="10" y="{20 + k * step}" fill="{colour}"{weight} xml:space="preserve">'
                    f'{html.escape(text[:110])}</text>')
    body.append("</svg>")
    return "\n".join(body)


if __name__ == "__main__":
    target = Path(sys.argv[1] if len(sys.argv) > 1 else REPO / "docs" / "images" / "sidebar.svg")
    target.write_text(svg(outline()), encoding="utf-8")
    print(target)
