"""Package layout for ``pip install .`` (metadata in pyproject.toml): the package plus the bundled presets.

``presets/`` lives beside the package in the repository and is installed as
``kinect_retarget/presets`` (where ``core.presets`` looks when there is no
repository around it), as the extension build stages it.
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["kinect_retarget", "kinect_retarget.*"]) + ["kinect_retarget.presets"],
    package_dir={"kinect_retarget.presets": "presets"},
    package_data={"kinect_retarget.presets": ["*.json"], "kinect_retarget.models": ["*.npz", "references/*.npz"]},
)
