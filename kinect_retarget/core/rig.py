"""A rig's rest data as plain arrays: what retargeting needs to know about an armature.

Produced from a Blender armature by ``kinect_retarget.blender.rest`` (or from a
fixture file in tests) and consumed by ``kinect_retarget.core.retarget``; no bpy here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TAIL_RATIO = 6.0
"""A bone longer than this many times its reference length (below) has a display tail, not a geometric one."""


def plausible_tails(heads: np.ndarray, tails: np.ndarray, parents: np.ndarray, ratio: float = TAIL_RATIO
                    ) -> np.ndarray:
    """Bone tails ``(B, 3)`` with implausible lengths cut back along the bone, in armature units.

    A bone's tail is display data wherever the file had no tails to give:
    Blender's glTF importer invents them (a Mixamo Hips 10 m long, thighs
    40 m long, feet 15 m long on a character 1.8 m tall), so geometry taken
    from tails (the floor under the rig, foot extremities, limb lengths)
    comes out metres off. Heads are joints and always right. The reference
    length of a bone with children is the distance from its head to its
    farthest child's head; of an end bone, the distance from its parent's
    head to its own (unknown when under 0.5 % of the skeleton's size: a
    control bone on its child's head). A bone more than ``ratio`` times that long gets its tail
    moved onto its own axis at the reference length; its direction (the
    bone's Y axis) is kept, so nothing that aims bones changes. Bones of
    ordinary rigs (the longest we know: a butterfly's wing, 4.5 times its
    children's distance) are left alone.
    """
    heads = np.asarray(heads, dtype=np.float64)
    tails = np.asarray(tails, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.intp)
    out = tails.copy()
    if not len(heads):
        return out
    length = np.linalg.norm(tails - heads, axis=-1)
    reach = np.zeros(len(heads))
    child = np.flatnonzero(parents >= 0)
    np.maximum.at(reach, parents[child], np.linalg.norm(heads[child] - heads[parents[child]], axis=-1))
    leaf = np.ones(len(heads), dtype=bool)
    leaf[parents[child]] = False
    end = leaf & (parents >= 0)
    reach[end] = np.linalg.norm(heads[end] - heads[parents[end]], axis=-1)
    size = float(np.ptp(heads, axis=0).max())
    cut = (reach > 0.005 * size) & (length > ratio * reach)  # a child on the head itself says nothing
    if cut.any():
        out[cut] = heads[cut] + (tails[cut] - heads[cut]) * (reach[cut] / length[cut])[:, None]
    return out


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

    def parent_relative(self) -> np.ndarray:
        """``(B, 4, 4)`` each bone's rest matrix relative to its parent's (``rest[parent]⁻¹ · rest[b]``; a root's
        own rest matrix, as the product ``I · rest[b]`` forward kinematics took): what forward kinematics
        chains. Computed once per ``rest_matrices`` array (an inverse per call cost more than the chaining,
        and wakes OpenBLAS's thread pool every time)."""
        cached = self.__dict__.get("_parent_relative")
        if cached is not None and cached[0] is self.rest_matrices:
            return cached[1]
        inv_rest = np.linalg.inv(self.rest_matrices)
        rel = np.array([np.eye(4) @ self.rest_matrices[b] if p < 0 else inv_rest[p] @ self.rest_matrices[b]
                        for b, p in enumerate(self.parents)]).reshape(-1, 4, 4)
        rel.flags.writeable = False
        self.__dict__["_parent_relative"] = (self.rest_matrices, rel)
        return rel

    def inverse_object_matrix(self) -> np.ndarray:
        """``object_matrix⁻¹`` (world → armature), computed once per ``object_matrix`` array (see ``parent_relative``).
        Both caches travel with a deep copy: a rig bound once and copied per take inverts nothing again."""
        cached = self.__dict__.get("_inverse_object")
        if cached is not None and cached[0] is self.object_matrix:
            return cached[1]
        inv = np.linalg.inv(self.object_matrix)
        inv.flags.writeable = False
        self.__dict__["_inverse_object"] = (self.object_matrix, inv)
        return inv

    def subset(self, bones) -> "RestData":
        """The rest data of ``bones`` (indices in hierarchy order, each one's parent among them unless it is a
        root), its parent-relative matrices taken from this one's (the same inverse per bone, no second one)."""
        bones = np.asarray(bones, dtype=np.intp)
        position = {int(b): k for k, b in enumerate(bones)}
        if any(self.parents[b] >= 0 and int(self.parents[b]) not in position for b in bones):
            raise ValueError(f"rest data of {self.name}: a subset must keep every bone's parent")
        sub = RestData([self.bone_names[b] for b in bones], [position.get(int(self.parents[b]), -1) for b in bones],
                       self.rest_matrices[bones], self.tails[bones], self.object_matrix, self.name)
        rel = self.parent_relative()[bones]
        rel.flags.writeable = False
        sub.__dict__["_parent_relative"] = (sub.rest_matrices, rel)
        return sub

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

    def world_tails(self) -> np.ndarray:
        """Rest tails in world metres, ``(B, 3)``."""
        t = np.c_[self.tails, np.ones(len(self.tails))]
        return (t @ self.object_matrix.T)[:, :3]

    def below(self, bones) -> list[int]:
        """Indices of the named bones and every bone under them (the names the rig lacks are ignored)."""
        tops = {self.index(b) for b in bones if b in self.bone_names}
        out = []
        for b in range(len(self.bone_names)):
            p = b
            while p >= 0 and p not in tops:
                p = int(self.parents[p])
            if p >= 0:
                out.append(b)
        return out

    def floor_z(self, foot_bones=()) -> float:
        """World height of the floor the rig stands on at rest: the lowest head or tail of its feet (the
        ``foot_bones`` and everything under them), or of every bone when it names no feet it has. A
        root bone on the floor, a prop or a control below the feet says nothing about where they stand."""
        feet = self.below(foot_bones) or list(range(len(self.bone_names)))
        return float(min(self.world_heads()[feet, 2].min(), self.world_tails()[feet, 2].min()))

    def unit_scale(self) -> float:
        """Metres per armature unit (0.01 for a centimetre FBX import)."""
        return float(np.cbrt(abs(np.linalg.det(self.object_matrix[:3, :3]))))
