"""Package layout for ``pip install .`` (metadata in pyproject.toml): the package and the data it reads at run time.

The presets, the bundled models and references, and ``data/`` (sample take, trainer motions, action-sample
features, the mannequin) live inside the package folder, as the extension zip carries them.
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["kinect_retarget", "kinect_retarget.*"]),
    package_data={"kinect_retarget": ["presets/*.json", "models/*.npz", "models/references/*.npz",
                                      "data/*.npz", "data/*.krec", "data/*.blend", "data/trainers/*.krec"]},
)
