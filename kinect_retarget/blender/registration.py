"""Registers the add-on's classes, properties and handlers, and removes every one of them again.

Each module lists its ``classes``; they are registered in order and
unregistered in reverse. Unregistering also stops a running capture (its
reader process and thread), removes the overlay's draw handler and the file
load handler, so enabling and disabling twice leaves nothing behind.
"""

from __future__ import annotations

import atexit

import bpy
from bpy.app.handlers import persistent

from .capture import session as live
from .ui import operators, operators_live, overlay, panels, panels_live, prefs, props

MODULES = (props, prefs, operators, operators_live, panels, panels_live)


@persistent
def on_load_pre(*_args):
    """A file is about to load: end the capture cleanly (its take is kept) before its rigs go away."""
    take = live.stop_active("a file was loaded")
    overlay.remove()
    if take is not None:
        print(f"Kinect Retarget: capture stopped because a file was loaded; take kept at {take}")


@persistent
def on_load_post(*_args):
    forget_saved_tokens()
    overlay.sync(bpy.context.scene)


def forget_saved_tokens() -> int:
    """Drop the bridge token older versions saved in the scene (it is an add-on preference now,
    never written to a .blend); returns how many scenes had one."""
    count = 0
    for scene in bpy.data.scenes:
        # Blender 4.5 keeps a scene property's values as ID properties (scene["kinect"]); 5.0 keeps
        # them apart, and an unknown value stays a custom property of the group itself.
        for group in {id(g): g for g in (scene.get("kinect"), getattr(scene, "kinect", None))
                      if g is not None and hasattr(g, "keys")}.values():
            if "network_token" in group.keys():
                del group["network_token"]
                count += 1
                break
    return count


HANDLERS = ((bpy.app.handlers.load_pre, on_load_pre), (bpy.app.handlers.load_post, on_load_post))


def registered_classes() -> list[type]:
    """Every class the add-on registers, in registration order."""
    return [cls for module in MODULES for cls in module.classes]


_registered = False
_exit_hook = False


def _unregister_at_exit():
    """Blender as a Python module (``bpy``) never frees the add-on itself, and Blender 4.5's module then hangs
    for ever at interpreter exit while a Python handler or property callback is still registered (a script
    or test that enables the add-on and just ends would never return). Leave as a disabled add-on does."""
    if _registered:
        try:
            unregister()
        except Exception as e:  # at exit: say it, never keep the process from ending
            print(f"Kinect Retarget: could not unregister at exit: {type(e).__name__}: {e}")


def register():
    global _registered, _exit_hook
    for module in MODULES:
        module.register()
    for handler_list, fn in HANDLERS:
        if fn not in handler_list:
            handler_list.append(fn)
    _registered = True
    if not bpy.app.binary_path and not _exit_hook:  # the bpy module (Blender itself frees add-ons on quit)
        atexit.register(_unregister_at_exit)
        _exit_hook = True


def unregister():
    global _registered
    _registered = False
    live.stop_active("the add-on was disabled")
    overlay.remove()
    for handler_list, fn in HANDLERS:
        while fn in handler_list:
            handler_list.remove(fn)
    for module in reversed(MODULES):
        module.unregister()
