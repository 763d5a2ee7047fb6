"""Add-on preferences: the reader's interpreter, the take folder, network ports and default presets.

``get()`` returns the registered preferences when the add-on is enabled and a
plain object with the same defaults otherwise (the bpy module in tests imports
the package without enabling it as an add-on).
"""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty

from ...io.paths import private_folder

from . import selftest
from .props import SMOOTHING

ADDON_PACKAGE = __package__.rsplit(".", 2)[0]  # this module is <add-on>.blender.ui.prefs
"""``kinect_retarget`` from a checkout, ``bl_ext.user_default.kinect_retarget`` installed as an extension."""

DEFAULTS = dict(reader_python="", take_folder="", osc_port=7000, tcp_port=7300, default_preset="auto",
                default_smoothing="holt", network_token="", reader_silence_restart=10.0)


class KinectRetargetPreferences(bpy.types.AddonPreferences):
    """Where the add-on keeps takes, how it starts its reader and what new performers start with."""

    bl_idname = ADDON_PACKAGE

    reader_python: StringProperty(
        name="Reader Interpreter", subtype="FILE_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"}, default=DEFAULTS["reader_python"],
        description="Python that runs the reader process; empty = the one Blender runs (recommended)")
    take_folder: StringProperty(
        name="Take Folder", subtype="DIR_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"}, default=DEFAULTS["take_folder"],
        description="Where recorded takes go; empty = the extension's own user folder")
    osc_port: IntProperty(name="OSC Port", default=DEFAULTS["osc_port"], min=1, max=65535,
                          description="UDP port the OSC source listens on (NI mate sends to 7000, OSCeleton 7110)")
    tcp_port: IntProperty(name="Bridge Port", default=DEFAULTS["tcp_port"], min=1, max=65535,
                          description="Default TCP port of the network bridge")
    default_preset: StringProperty(name="Default Preset", default=DEFAULTS["default_preset"],
                                   description="Preset new performer slots start with ('auto' = detect)")
    default_smoothing: EnumProperty(name="Default Smoothing", items=SMOOTHING, default=DEFAULTS["default_smoothing"],
                                    description="Jitter filter new performer slots start with")
    network_token: StringProperty(
        name="Bridge Token", subtype="PASSWORD", default=DEFAULTS["network_token"],
        description="The token the remote reader (--serve) was started with. Kept in the preferences, never in "
                    "a .blend; it reaches the reader through its environment, never its command line")
    reader_silence_restart: FloatProperty(
        name="Restart Silent Reader", default=DEFAULTS["reader_silence_restart"], min=2.0, max=600.0,
        unit="TIME_ABSOLUTE",
        description="Seconds without a single line from the reader (a hung driver, a stopped process) "
                    "before it is restarted; the sidebar says 'reader silent' after 1 s")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "reader_python")
        layout.prop(self, "take_folder")
        layout.label(text=f"Takes now go to: {take_folder()}")
        row = layout.row()
        row.prop(self, "osc_port")
        row.prop(self, "tcp_port")
        row = layout.row()
        row.prop(self, "default_preset")
        row.prop(self, "default_smoothing")
        row = layout.row()
        row.prop(self, "network_token")
        row.prop(self, "reader_silence_restart")
        _draw_check(layout.box())


def _draw_check(box) -> None:
    """The Check Installation button, its progress bar while it runs, and each step's result."""
    check = selftest.CHECK
    row = box.row()
    row.operator("kinect.check_installation", icon="CHECKMARK")
    row.operator("kinect.copy_check_report", icon="COPYDOWN")
    if check["running"]:
        total = len(selftest.STEPS)
        box.progress(factor=check["done"] / total, type="BAR",
                     text=f"checking: step {min(check['done'] + 1, total)} of {total}")
    for r in check["results"]:
        col = box.column(align=True)
        col.label(text=f"{r.name} ({r.seconds:.1f} s)", icon="CHECKMARK" if r.passed else "ERROR")
        col.label(text=f"    {r.message}")
    if check["report"] is not None and not check["running"]:
        box.label(text="every step passed" if check["report"]["passed"] else "some steps failed: copy the report "
                  "into a bug report", icon="INFO")


classes = (KinectRetargetPreferences,)


# Register in order, unregister in reverse (Blender's own helper).
register, unregister = bpy.utils.register_classes_factory(classes)


def get(context=None):
    """The add-on's preferences, or an object with the defaults when it is not enabled as an add-on."""
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON_PACKAGE)
    if addon is not None and addon.preferences is not None:
        return addon.preferences
    return SimpleNamespace(**DEFAULTS)


def reader_python(context=None) -> str:
    """The interpreter for the reader subprocess (the user's override, else Blender's own Python)."""
    override = bpy.path.abspath(get(context).reader_python) if get(context).reader_python else ""
    return override or sys.executable


def take_folder(context=None) -> Path:
    """Folder for new takes: the preference, else the extension's user path, else a private folder of
    this user in Blender's user data (mode 0700; ``ConfigError`` when another user owns it)."""
    chosen = get(context).take_folder
    if chosen:
        return Path(bpy.path.abspath(chosen))
    if ADDON_PACKAGE.startswith("bl_ext."):
        return Path(bpy.utils.extension_path_user(ADDON_PACKAGE, path="takes", create=True))
    return private_folder(Path(bpy.utils.user_resource("DATAFILES")) / "kinect_retarget" / "takes")


def network_token(context=None) -> str:
    """The bridge token from the preferences (empty when none is set)."""
    return getattr(get(context), "network_token", "") or ""
