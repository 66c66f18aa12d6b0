"""The ``bvh`` pose format: a head joint of a BioVision hierarchy (motion-capture skeleton)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.core.errors import PoseError
from analysis.core.rotations import axis_rotation, matrix_to_euler
from analysis.corpus.bvh import parse_bvh
from analysis.corpus.formats.base import PoseData, PoseFormat

__all__ = ["BvhFormat", "FORWARD_DEG"]

#: rotation of the character frame into the project frame, per facing direction (y up)
FORWARD_DEG = {"+z": 0.0, "-z": 180.0, "+x": -90.0, "-x": 90.0}


class BvhFormat(PoseFormat):
    """BioVision BVH: a named head joint relative to a named root joint.

    Parsed by :func:`analysis.corpus.bvh.parse_bvh`. Each joint's local rotation is the
    product of its rotation channels **in the order they are listed** (``CHANNELS 3 Zrotation Xrotation Yrotation`` → ``Rz·Rx·Ry``, degrees, right-
    handed, column vectors: BVH's usual reading), and a joint's rotation relative to an
    ancestor is the product of the local rotations below that ancestor down to the joint:
    ``R_head←root = R_c1 · R_c2 ··· R_head`` (c1 the child of ``root`` on the path). ``root``
    defaults to the hierarchy's ROOT and is then itself included (head orientation in the
    world); name a torso joint (``Spine2``, ``Chest``) to get the head relative to the torso,
    which is what the paper's camera-facing speaker measures.

    Axes. BVH offsets define the rest pose in a frame with y up (the BVH norm); ``forward``
    says where the character faces in that frame (``+z``: CMU, Mixamo, BEAT; also ``-z``,
    ``+x``, ``-x``). A character facing +z with y up has x to its left = the viewer's right:
    exactly the project's head frame, so for ``forward: +z`` the rotation is taken as is;
    otherwise it is conjugated by the rotation about y that turns ``forward`` into +z:
    ``R = M·R_bvh·Mᵀ``. The rest pose is the neutral head pose.
    """

    name = "bvh"
    options = {"joint": "Head", "root": None, "forward": "+z"}
    suffixes = (".bvh",)

    def read(self, path: Path, *, joint="Head", root=None, forward="+z") -> PoseData:
        if forward not in FORWARD_DEG:
            raise PoseError(f"BVH {path}: pose option forward={forward!r}; use one of "
                            f"{', '.join(FORWARD_DEG)} (the direction the character faces, y up)")
        bvh = parse_bvh(path)
        names = bvh.names

        def find(name, what):
            if name not in names:
                close = [n for n in names if n.lower().endswith(str(name).lower())]
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise PoseError(f"BVH file {path} has no joint named {name!r} for pose option "
                                f"{what}{hint}; its joints are {', '.join(names)}: set "
                                f"`{what}:` in the manifest's pose entry")
            return names.index(name)

        j = find(joint, "joint")
        chain = bvh.ancestry(j)
        if root is not None:
            r = find(root, "root")
            if r not in chain:
                raise PoseError(f"BVH file {path}: root {root!r} is not an ancestor of joint "
                                f"{joint!r} (its ancestors: "
                                f"{', '.join(names[c] for c in chain[1:]) or 'none'}); choose "
                                "one on the path from the hierarchy root to the head")
            chain = chain[:chain.index(r)]
        n_frames = bvh.motion.shape[0]
        R = np.broadcast_to(np.eye(3), (n_frames, 3, 3)).copy()
        for jj in reversed(chain):  # root side first
            R = R @ bvh.local_rotation(jj)
        M = axis_rotation("Y", np.deg2rad(FORWARD_DEG[forward]))
        R = M @ R @ M.T
        if n_frames < 2:
            raise PoseError(f"BVH file {path} has {n_frames} frame(s); at least 2 needed")
        return PoseData(matrix_to_euler(R), bvh.fps, np.ones(n_frames, bool))
