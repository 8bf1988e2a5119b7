"""The energy landscape around a tracked frame's pose (for ``notebooks/tour.ipynb``).

:func:`frame_energy` rebuilds what the tracker optimized at frame t (the result's saved config,
the take's appearance models from the key frames, the frame's windows and observation) and
returns a function of a batch of poses for each energy variant; :func:`sweep` evaluates it on a
1-D or 2-D grid of offsets of one or two DoFs around a pose.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from mocap.errors import InputError

#: COCO-17 limbs (keypoint index pairs) for skeleton drawings.
COCO17_LIMBS = ((0, 1), (0, 2), (1, 3), (2, 4), (5, 6), (5, 7), (7, 9), (6, 8), (8, 10), (5, 11), (6, 12),
                (11, 12), (11, 13), (13, 15), (12, 14), (14, 16))


@dataclass
class FrameEnergy:
    """E_opt of frame t for a batch of poses, one function per energy variant."""

    t: int
    pose: torch.Tensor  # (39,) the tracked pose at t
    dof_names: tuple[str, ...]
    energies: dict[str, Callable[[torch.Tensor], torch.Tensor]]
    lower: torch.Tensor
    upper: torch.Tensor

    def dof(self, name: str) -> int:
        if name not in self.dof_names:
            raise InputError(f"no DoF '{name}' (DoFs: {', '.join(self.dof_names)})")
        return self.dof_names.index(name)


def frame_energy(take_path: str | Path, result: str | Path, t: int, variants: dict[str, dict],
                 cameras: list[str] | None = None, init: str = "gt") -> FrameEnergy:
    """The tracker's energy at timeline frame ``t`` of a result, for several energy variants.

    variants: name -> overrides of the result config's ``energy`` section (e.g.
    ``{"use_view_view": True}``); ``{}`` is the energy the run used.
    """
    from mocap.body import BodyModel
    from mocap.config import load_config
    from mocap.energy import PoseEnergy
    from mocap.results.motion_npz import read_motion_npz
    from mocap.take import Take
    from mocap.track.appearance import build_appearance
    from mocap.track.config import TrackConfig
    from mocap.track.run import key_frame_poses
    from mocap.track.tracker import Tracker

    result = Path(result)
    cfg = load_config(TrackConfig, result / "config.yaml", ["device=cpu"])
    motion = read_motion_npz(result / "motion.npz", required=("pose", "frame_index"))
    index = [int(f) for f in motion.frame_index.tolist()]
    if t not in index:
        raise InputError(f"frame {t} is not in the result (frames {index[0]}..{index[-1]})")
    take = Take.open(take_path, cameras=cameras, init=init)
    try:
        phenotype = (motion.shape or {}).get("phenotype", {})
        model = BodyModel.create(phenotype, triangles=cfg.body.triangles)
        init_frames = [int(k["frame"]) for k in take.init["keyframes"]]
        key_frames = sorted(set(cfg.keyframes.frames or init_frames[:1]))
        key_poses = key_frame_poses(take, model, key_frames, init)
        appearance = build_appearance(model, take, key_poses, cfg.foreground,
                                      cfg.background if cfg.use_background else None, cfg.warp)
        tracker = Tracker(take, model, appearance, cfg, torch.Generator().manual_seed(0))
        row = index.index(t)
        pose = torch.as_tensor(motion.pose[row], dtype=model.dtype)
        prev_t = index[row - 1] if row > 0 else None
        prev_pose = torch.as_tensor(motion.pose[row - 1], dtype=model.dtype) if row > 0 else pose
        rects, size, origin = tracker.frame_windows(t, prev_pose, prev_t)
        obs, _, _ = tracker.observation(t, rects, size, origin, prev_pose)
        energies = {}
        for name, over in variants.items():
            ecfg = dataclasses.replace(cfg.energy, **over)
            energy = PoseEnergy(model.faces, obs, ecfg)  # the full rasterizer (exact, as the sampler's)

            def fn(poses: torch.Tensor, energy=energy) -> torch.Tensor:
                poses = torch.as_tensor(poses, dtype=model.dtype).reshape(-1, 39)
                return energy(model.vertices(poses)).total

            energies[name] = fn
    finally:
        take.close()
    return FrameEnergy(t, pose, tuple(model.dof_names), energies, model.skeleton.lower, model.skeleton.upper)


def sweep(fe: FrameEnergy, variant: str, dofs: list[str], offsets: list[np.ndarray], chunk: int = 64) -> np.ndarray:
    """E_opt on the grid ``pose + offsets`` of one or two DoFs: shape (len(o1),) or (len(o1), len(o2))."""
    if not 1 <= len(dofs) <= 2 or len(offsets) != len(dofs):
        raise InputError("sweep one or two DoFs, with one offset array each")
    idx = [fe.dof(d) for d in dofs]
    grids = np.meshgrid(*offsets, indexing="ij")
    poses = fe.pose.repeat(grids[0].size, 1).clone()
    for i, g in zip(idx, grids):
        poses[:, i] += torch.as_tensor(g.reshape(-1), dtype=poses.dtype)
    fn = fe.energies[variant]
    values = torch.cat([fn(poses[k:k + chunk]) for k in range(0, poses.shape[0], chunk)])
    return values.reshape(grids[0].shape).cpu().numpy()
