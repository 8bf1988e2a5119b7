"""A motion clip on the CMU MotionBuilder skeleton, in the project's world frame and units.

:func:`clip_from_bvh` maps a BVH file (Y up, the actor facing +Z at rest, file units) into the
world of the project (z up, metres, the actor facing -y at rest, x = the actor's left): a proper
rotation ``M`` of +90 degrees about x, applied to offsets, root positions and (by conjugation,
``M L M^T``) to every local rotation, so that forward kinematics commutes with it.

Frame 0 of the CMU conversions is the converter's reference pose, not captured motion; it is
dropped by default (see :func:`is_reference_frame`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from mocap.errors import MotionError
from mocap.motion.bvh import BVH, ROTATION_CHANNELS
from mocap.motion.names import canonical_names

#: BVH (Y up, facing +Z) -> world (z up, facing -y): x -> x, y -> z, z -> -y.
BVH_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: Metres per unit of the CMU MotionBuilder conversions (lengths in inches / 0.45).
CMU_UNIT = 0.0254 / 0.45


@dataclass
class Clip:
    """Joint rotations and root path of a motion on the CMU MotionBuilder skeleton.

    Attributes:
        names: (J,) canonical joint names (see :mod:`mocap.motion.names`).
        parents: (J,) parent index, -1 for the root.
        offsets: (J, 3) rest offsets from the parent, world axes, metres.
        end_sites: joint index -> (3,) End Site offset, world axes, metres.
        root: (T, 3) root joint position, world metres.
        rotations: (T, J, 3, 3) local joint rotations in world axes (``M L M^T``).
        fps: frames per second.
        source: where it came from (for messages).
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    end_sites: dict[int, np.ndarray]
    root: np.ndarray
    rotations: np.ndarray
    fps: float
    source: str = "clip"
    notes: list[str] = field(default_factory=list)

    @property
    def num_frames(self) -> int:
        return int(self.root.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    def index(self, name: str) -> int:
        return self.names.index(name)

    def world(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (T, J, 3, 3) and joint positions (T, J, 3)."""
        T, J = self.rotations.shape[:2]
        G = np.empty((T, J, 3, 3))
        p = np.empty((T, J, 3))
        for j, par in enumerate(self.parents):
            if par < 0:
                G[:, j] = self.rotations[:, j]
                p[:, j] = self.root
            else:
                G[:, j] = G[:, par] @ self.rotations[:, j]
                p[:, j] = p[:, par] + G[:, par] @ self.offsets[j]
        return G, p

    def rest_positions(self) -> np.ndarray:
        """(J, 3) joint positions with every rotation at identity and the root at the origin."""
        p = np.zeros((len(self.names), 3))
        for j, par in enumerate(self.parents):
            if par >= 0:
                p[j] = p[par] + self.offsets[j]
        return p

    def frames(self, idx: np.ndarray | slice) -> "Clip":
        """The clip restricted to some frames (same fps)."""
        return replace(self, root=self.root[idx].copy(), rotations=self.rotations[idx].copy(),
                       notes=list(self.notes))


def is_reference_frame(bvh: BVH) -> bool:
    """True when frame 0 looks like a converter's reference pose rather than capture.

    The CMU conversions write whole-degree angles there (zeros, and the few angles that bring
    the skeleton to its T-pose); captured frames never have every angle a whole degree.
    """
    if bvh.num_frames < 2:
        return False
    rot_cols = [s.start + k for s, ch in zip(bvh.channel_slices(), bvh.channels)
                for k, c in enumerate(ch) if c in ROTATION_CHANNELS]
    if not rot_cols:
        return False
    f0, f1 = bvh.values[0, rot_cols], bvh.values[1, rot_cols]
    whole = np.abs(f0 - np.round(f0)) < 1e-6
    return bool(whole.all() and not (np.abs(f1 - np.round(f1)) < 1e-6).all())


def guess_units(bvh: BVH) -> float:
    """Metres per file unit from the standing height of the root at rest.

    The root stands 0.8 to 1.1 m above the lowest rest point for an adult; the file is taken to
    be in metres, CMU units (inch / 0.45), centimetres or millimetres accordingly.
    """
    p = bvh.rest_positions()
    ends = [p[j] + off for j, off in bvh.end_sites.items()]
    allp = np.concatenate([p, np.asarray(ends).reshape(-1, 3)])
    height = float(p[0, 1] - allp[:, 1].min())
    for scale in (1.0, CMU_UNIT, 0.01, 0.001):
        if 0.45 <= height * scale <= 1.4:
            return scale
    raise MotionError(
        f"cannot tell the units of this BVH (root {height:.3g} units above the feet at rest); "
        "give the scale in metres per unit"
    )


def clip_from_bvh(
    bvh: BVH,
    source: str = "BVH",
    scale: float | None = None,
    drop_reference: bool | None = None,
) -> Clip:
    """Map a BVH on the CMU MotionBuilder skeleton into the world frame.

    Args:
        bvh: the parsed file (Y up, the actor facing +Z at rest, as CMU and most tools).
        scale: metres per file unit; None guesses it (:func:`guess_units`).
        drop_reference: drop frame 0; None drops it when it is a reference pose.
    Raises:
        MotionError listing the expected joint names if the joints cannot be mapped.
    """
    names = canonical_names(bvh.names, source)
    if bvh.num_frames == 0:
        raise MotionError(f"{source}: BVH has no frames")
    if scale is None:
        scale = guess_units(bvh)
    if drop_reference is None:
        drop_reference = is_reference_frame(bvh)
    if drop_reference and bvh.num_frames > 1:
        bvh = bvh.subset_frames(slice(1, None))
    M = BVH_TO_WORLD
    L = bvh.local_rotations()
    tr = bvh.local_translations()
    rotations = M @ L @ M.T
    offsets = bvh.offsets @ M.T * scale
    root = tr[:, 0] @ M.T * scale
    end_sites = {j: M @ off * scale for j, off in bvh.end_sites.items()}
    fps = bvh.fps
    if abs(fps - round(fps)) < 1e-3 * fps:  # "Frame Time: .0083333" means 120 fps
        fps = float(round(fps))
    return Clip(names, bvh.parents.copy(), offsets, end_sites, root, rotations, fps, source)


def load_clip(path, scale: float | None = None, drop_reference: bool | None = None) -> Clip:
    """Read a BVH file on the CMU MotionBuilder skeleton as a world-frame clip."""
    from mocap.motion.bvh import read_bvh

    return clip_from_bvh(read_bvh(path), source=str(path), scale=scale, drop_reference=drop_reference)
