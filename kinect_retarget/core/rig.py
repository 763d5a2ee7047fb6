"""A rig's rest data as plain arrays: what retargeting needs to know about an armature.

Produced from a Blender armature by ``kinect_retarget.blender.rest`` (or from a
fixture file in tests) and consumed by ``kinect_retarget.core.retarget``; no bpy here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RestData:
    """Rest pose of an armature.

    ``bone_names (B,)`` in hierarchy order (every parent before its children);
    ``parents (B,)`` index of each bone's parent, -1 for roots;
    ``rest_matrices (B, 4, 4)`` each bone's rest matrix in armature space
    (``Bone.matrix_local``: the head at the translation, Y along the bone);
    ``tails (B, 3)`` rest tails in armature space;
    ``object_matrix (4, 4)`` the armature object's world matrix at rest
    (Mixamo FBX imports carry scale 0.01 and a 90° X rotation here).
    Lengths are in the armature's own units; ``object_matrix`` turns them into metres.
    """

    bone_names: list[str]
    parents: np.ndarray
    rest_matrices: np.ndarray
    tails: np.ndarray
    object_matrix: np.ndarray = field(default_factory=lambda: np.eye(4))
    name: str = "Armature"

    def __post_init__(self):
        self.parents = np.asarray(self.parents, dtype=np.intp)
        self.rest_matrices = np.asarray(self.rest_matrices, dtype=np.float64)
        self.tails = np.asarray(self.tails, dtype=np.float64)
        self.object_matrix = np.asarray(self.object_matrix, dtype=np.float64)
        b = len(self.bone_names)
        if self.parents.shape != (b,) or self.rest_matrices.shape != (b, 4, 4) or self.tails.shape != (b, 3):
            raise ValueError(f"rest data of {self.name}: inconsistent shapes for {b} bones")
        for i, p in enumerate(self.parents):
            if p >= i:
                raise ValueError(f"rest data of {self.name}: bone {self.bone_names[i]!r} comes before its parent")

    @property
    def heads(self) -> np.ndarray:
        """Rest heads in armature space, ``(B, 3)``."""
        return self.rest_matrices[:, :3, 3]

    def index(self, bone: str) -> int:
        return self.bone_names.index(bone)

    def world_heads(self) -> np.ndarray:
        """Rest heads in world metres, ``(B, 3)``."""
        h = np.c_[self.heads, np.ones(len(self.heads))]
        return (h @ self.object_matrix.T)[:, :3]

    def unit_scale(self) -> float:
        """Metres per armature unit (0.01 for a centimetre FBX import)."""
        return float(np.cbrt(abs(np.linalg.det(self.object_matrix[:3, :3]))))
