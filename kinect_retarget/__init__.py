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


def self_test(report_path=None) -> dict:
    """Check the installation: reader, capture, bake, export, coach, actions and devices on the bundled data.

    Returns the report (``passed``, and one plain sentence and duration per step); writes it as JSON to
    ``report_path`` when given. Needs Blender (or the bpy module); leaves the scene and folders as they were.
    """
    from .blender.ui.selftest import self_test as run

    return run(report_path)
