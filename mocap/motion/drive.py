"""Driving the anny ``cmu_mb`` body with a clip: the true actor of a synthetic take.

anny's ``cmu_mb`` rig has the bones of the CMU MotionBuilder BVH skeleton, but its rest pose is
anny's A-pose (arms down, elbows slightly bent) while the BVH rest has its own bone directions
(arms out, thighs spread). Each bone c is therefore posed in world orientation, not by copying
local angles::

    G_c(t) = Q_c(t) C_c,   anny bone world orientation = G_c(t) R_c

with Q_c the BVH joint's world rotation, R_c anny's rest bone frame and C_c the smallest
rotation that turns anny's rest bone direction onto the BVH's rest bone direction (both measured
between the same two joints). anny's ``world-orient`` parameterisation then keeps anny's bone
lengths (heads follow their parents). Bones whose BVH rest direction is a convention or the
subject's build rather than a pose (:data:`KEEP_ANNY_REST`: spine, neck, hands...) take their
parent's C instead, so anny keeps its natural spine curve. The root path is scaled by the ratio of the leg lengths
so that strides fit the body, and the body is set on the floor (z = 0) from its lowest points.
The pelvis itself is oriented from its landmarks (hip joints, base of the spine), see
:meth:`AnnyDriver.pelvis_orientation`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from mocap.body import anny_source
from mocap.body.skeleton import JOINTS
from mocap.errors import MotionError
from mocap.motion.clip import Clip


class DrivenBody(NamedTuple):
    """The true posed anny body for T frames (world, metres, z up, standing on z = 0).

    vertices: (T, N, 3) full anny mesh; heads, tails: (T, 31, 3) bone ends; bone_names: (31,);
    pelvis_R: (T, 3, 3) world rotation of the pelvis (Hips bone) from its rest.
    """

    vertices: torch.Tensor
    heads: torch.Tensor
    tails: torch.Tensor
    bone_names: list[str]
    pelvis_R: torch.Tensor


#: Bones whose BVH rest direction is the capture skeleton's convention or build, not a pose: the
#: spine and neck (vertical in the CMU rest, curved in a real back and in anny), pelvis to hip
#: joint, chest to shoulder, the hands and fingers. They keep anny's own rest shape: they take
#: their parent's correction, so only the clip's rotations relative to the parent act on them.
#: The limbs (arms, legs, feet) are aligned: their rest directions differ by a pose (T vs A).
KEEP_ANNY_REST = ("LHipJoint", "RHipJoint", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
                  "LeftShoulder", "RightShoulder", "LeftHand", "RightHand", "LeftFingerBase",
                  "RightFingerBase", "LeftHandFinger1", "RightHandFinger1", "LThumb", "RThumb")


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation (3, 3) taking direction a onto direction b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1 + 1e-9:  # opposite: half turn about any axis normal to a
        n = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(n) < 1e-6:
            n = np.cross(a, [0.0, 1.0, 0.0])
        n /= np.linalg.norm(n)
        return 2 * np.outer(n, n) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


class AnnyDriver:
    """Poses anny's full mesh of one phenotype from clips on the CMU MotionBuilder skeleton."""

    def __init__(self, phenotype: dict[str, float] | None = None):
        self.model = anny_source.anny_model()
        self.phenotype = anny_source.check_phenotype(phenotype)
        self.bone_names = list(self.model.bone_labels)
        self.bone_parents = [int(p) for p in self.model.bone_parents]
        with torch.no_grad():
            out = self.model(phenotype_kwargs=self._phenotype_tensors())
        self.dtype = out["rest_vertices"].dtype
        # anny centres the body at the origin; the project stands it on z = 0 at rest.
        self.lift = -float(out["rest_vertices"][0, :, 2].min())
        self.rest_poses = out["rest_bone_poses"][0].double()  # (31, 4, 4)
        self.rest_heads = out["rest_bone_heads"][0].double().numpy()
        self.rest_tails = out["rest_bone_tails"][0].double().numpy()
        # The child whose head is this bone's tail (the chain its direction follows).
        self.tail_child: list[int | None] = []
        for c in range(len(self.bone_names)):
            kids = [k for k, p in enumerate(self.bone_parents) if p == c]
            d = [np.linalg.norm(self.rest_heads[k] - self.rest_tails[c]) for k in kids]
            self.tail_child.append(kids[int(np.argmin(d))] if kids and min(d) < 1e-4 else None)

    def _phenotype_tensors(self) -> dict[str, torch.Tensor]:
        return {k: torch.tensor([v], dtype=torch.float64) for k, v in self.phenotype.items()}

    # ------------------------------------------------------------------ rest alignment
    def leg_length(self) -> float:
        """Hip to ankle along the left leg at rest, metres."""
        i = {n: k for k, n in enumerate(self.bone_names)}
        h = self.rest_heads
        return float(np.linalg.norm(h[i["LeftLeg"]] - h[i["LeftUpLeg"]])
                     + np.linalg.norm(h[i["LeftFoot"]] - h[i["LeftLeg"]]))

    def rest_corrections(self, clip: Clip) -> np.ndarray:
        """(31, 3, 3) C_c per anny bone (identity for bones the clip does not have)."""
        cidx = {n: k for k, n in enumerate(clip.names)}
        P = clip.rest_positions()
        C = np.broadcast_to(np.eye(3), (len(self.bone_names), 3, 3)).copy()
        have = np.zeros(len(self.bone_names), dtype=bool)
        for c, name in enumerate(self.bone_names):
            if c == 0:  # the pelvis: from its landmarks (see pelvis_orientation)
                C[0] = self._pelvis_frames(clip, clip.rest_positions()[None])[0] @ self._anny_pelvis_frame().T
                have[0] = True
                continue
            if name not in cidx or name in KEEP_ANNY_REST:
                continue
            a = b = None
            k = c
            # Follow the tail chain until the BVH has a bone of non-zero length there.
            while True:
                nxt = self.tail_child[k]
                if nxt is None:
                    j = cidx[name]
                    if j in clip.end_sites and np.linalg.norm(clip.end_sites[j]) > 1e-6 and k == c:
                        a = self.rest_tails[c] - self.rest_heads[c]
                        b = clip.end_sites[j]
                    break
                if self.bone_names[nxt] not in cidx:
                    break
                bvec = P[cidx[self.bone_names[nxt]]] - P[cidx[name]]
                if np.linalg.norm(bvec) > 1e-6:
                    a = self.rest_heads[nxt] - self.rest_heads[c]
                    b = bvec
                    break
                k = nxt
            if a is not None:
                C[c] = _min_rotation(a, b)
                have[c] = True
        for c in range(len(self.bone_names)):  # parents come first in anny's order
            if not have[c] and self.bone_parents[c] >= 0:
                C[c] = C[self.bone_parents[c]]
        return C

    def stride_scale(self, clip: Clip) -> float:
        """Ratio of anny's leg length to the clip skeleton's (applied to the root path)."""
        i = clip.index
        bvh_leg = float(np.linalg.norm(clip.offsets[i("LeftLeg")]) + np.linalg.norm(clip.offsets[i("LeftFoot")]))
        if bvh_leg <= 0:
            raise MotionError(f"{clip.source}: the clip's left leg has zero length")
        return self.leg_length() / bvh_leg

    def world_orientations(self, clip: Clip) -> np.ndarray:
        """(T, 31, 3, 3) world rotation G_c(t) (rest to posed) of every anny bone."""
        cidx = {n: k for k, n in enumerate(clip.names)}
        Q, P = clip.world()
        C = self.rest_corrections(clip)
        T = clip.num_frames
        G = np.empty((T, len(self.bone_names), 3, 3))
        for c, name in enumerate(self.bone_names):
            if c == 0:
                G[:, 0] = self.pelvis_orientation(clip, P)
            elif name in cidx:
                G[:, c] = Q[:, cidx[name]] @ C[c]
            else:
                G[:, c] = G[:, self.bone_parents[c]]
        return G

    def pelvis_orientation(self, clip: Clip, P: np.ndarray) -> np.ndarray:
        """(T, 3, 3) pelvis rotation from the pelvis' own landmarks, not from the root's rotation.

        Captures differ in how their root is oriented relative to the pelvis (CMU subject 05's
        root is pitched 30 degrees against its spine); the hip joints and the base of the spine
        are what a pelvis is. Frame: x along the hips (right to left), z from their middle to the
        spine joint, made orthonormal; the rotation maps anny's rest frame onto the clip's.
        """
        return self._pelvis_frames(clip, P) @ self._anny_pelvis_frame().T

    @staticmethod
    def _frame(left: np.ndarray, right: np.ndarray, spine: np.ndarray) -> np.ndarray:
        x = left - right
        x = x / np.linalg.norm(x, axis=-1, keepdims=True)
        up = spine - (left + right) / 2
        z = up - (up * x).sum(-1, keepdims=True) * x
        z = z / np.linalg.norm(z, axis=-1, keepdims=True)
        return np.stack([x, np.cross(z, x), z], axis=-1)  # columns x, y, z

    def _pelvis_frames(self, clip: Clip, P: np.ndarray) -> np.ndarray:
        ci = clip.index
        return self._frame(P[:, ci("LeftUpLeg")], P[:, ci("RightUpLeg")], P[:, ci("Spine")])

    def _anny_pelvis_frame(self) -> np.ndarray:
        bi = {n: k for k, n in enumerate(self.bone_names)}
        h = self.rest_heads
        return self._frame(h[bi["LeftUpLeg"]], h[bi["RightUpLeg"]], h[bi["Spine"]])

    # ------------------------------------------------------------------ posing
    @torch.no_grad()
    def drive(self, clip: Clip, batch: int = 64, floor_quantile: float = 0.02) -> DrivenBody:
        """Pose the body for every frame of a clip.

        The root starts at the world origin (horizontally) and keeps the clip's heading; its
        height is set so that the lowest body point is on z = 0 at the ``floor_quantile`` of
        the frames (0.02: nearly never below the floor, robust to a glitched frame).
        """
        G = self.world_orientations(clip)
        s = self.stride_scale(clip)
        root = (clip.root - clip.root[0] * np.array([1.0, 1.0, 0.0])) * s  # (T, 3)
        R_rest = self.rest_poses[:, :3, :3].numpy()
        D = np.zeros(G.shape[:2] + (4, 4))
        D[..., :3, :3] = G @ R_rest
        D[..., 3, 3] = 1.0
        # anny's root head sits where the BVH root is; anny's frame is centred (unlifted).
        D[:, 0, :3, 3] = root
        verts, heads, tails = [], [], []
        ph = self._phenotype_tensors()
        for a in range(0, clip.num_frames, batch):
            pose = torch.as_tensor(D[a:a + batch], dtype=self.dtype)
            out = self.model(pose_parameters=pose, phenotype_kwargs=ph,
                             pose_parameterization="world-orient", return_bone_ends=True)
            verts.append(out["vertices"].double())
            heads.append(out["bone_heads"].double())
            tails.append(out["bone_tails"].double())
        verts = torch.cat(verts)
        heads = torch.cat(heads)
        tails = torch.cat(tails)
        lowest = verts[..., 2].min(dim=1).values
        dz = -float(torch.quantile(lowest, floor_quantile))
        shift = torch.tensor([0.0, 0.0, dz], dtype=torch.float64)
        return DrivenBody(verts + shift, heads + shift, tails + shift, self.bone_names,
                          torch.as_tensor(G[:, 0], dtype=torch.float64))


def joint_positions(body: DrivenBody) -> torch.Tensor:
    """(T, J, 3) the tracker's output joints (skeleton.JOINTS) on the true rig."""
    idx = {n: k for k, n in enumerate(body.bone_names)}
    cols = []
    for _, _, point in JOINTS:
        if point.endswith(":tail"):
            cols.append(body.tails[:, idx[point[:-5]]])
        else:
            cols.append(body.heads[:, idx[point]])
    return torch.stack(cols, dim=1)


def coco_keypoints(body: DrivenBody) -> torch.Tensor:
    """(T, 17, 3) COCO-17 keypoints by anny's regressor on the true full mesh."""
    from mocap.body.skeleton import COCO17_NAMES

    reg, labels = anny_source.coco_regressor()
    reg = reg[[labels.index(n) for n in COCO17_NAMES]].to(body.vertices.dtype)
    return torch.einsum("kn,tni->tki", reg, body.vertices)
