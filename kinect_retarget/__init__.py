"""Kinect Retarget: live Kinect body tracking retargeted onto Blender armatures.

Only ``register()``/``unregister()`` touch bpy, so ``core``, ``io`` and ``reader``
import in a plain Python interpreter (tests and the reader subprocess rely on it).
"""

__version__ = "0.1.0"


def register():
    from .blender import registration

    registration.register()


def unregister():
    from .blender import registration

    registration.unregister()
