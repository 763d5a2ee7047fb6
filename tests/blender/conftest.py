"""bpy tests: each starts from an empty factory file; ``addon`` registers the add-on for one test."""

from __future__ import annotations

import pytest

bpy = pytest.importorskip("bpy")


@pytest.fixture(autouse=True)
def clean_blend():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.fixture(scope="module")
def gltf_rig(tmp_path_factory):
    """The Mixamo fixture through Blender's FBX export, glTF export and glTF import (scale 0.01, Y-up bones)."""
    variants = pytest.importorskip("test_blend.variants")
    return variants.build_variant("gltf", tmp_path_factory.mktemp("rigs"), source="mixamo")


@pytest.fixture
def addon():
    """The add-on registered for the test, unregistered afterwards with no session or device list left."""
    import kinect_retarget
    from kinect_retarget.blender.ui import operators
    from kinect_retarget.blender.capture import session as live

    kinect_retarget.register()
    yield
    live.set_active(None)
    operators.DEVICE_CACHE.clear()
    kinect_retarget.unregister()
