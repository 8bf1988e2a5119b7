"""``mocap init --preview``: the initial mesh drawn over every view of every key frame.

One PNG per view and key frame, ``TAKE/init_preview/NAME_%06d.png``: the shaded mesh blended
over the undistorted frame, the model's COCO-17 keypoints (red) and the detected ones (green,
where confident), so a user can check the initialization before tracking.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from mocap.body import BodyModel
from mocap.cameras import project
from mocap.take import Take
from renderers import rasterize, shade_lambert

__all__ = ["write_previews"]

#: COCO-17 limbs drawn as lines.
LIMBS = ((5, 7), (7, 9), (6, 8), (8, 10), (5, 6), (11, 12), (5, 11), (6, 12), (11, 13), (13, 15), (12, 14), (14, 16), (0, 5), (0, 6))


@torch.no_grad()
def write_previews(
    take: Take, model: BodyModel, frames: list[int], poses: torch.Tensor, out_dir: Path,
    detections: tuple[np.ndarray, np.ndarray] | None = None, alpha: float = 0.55,
) -> list[Path]:
    """Draw the posed mesh over every view of every frame and write PNGs.

    poses (F, 39) for ``frames``; detections: optional (uv (F, C, 17, 2), conf (F, C, 17)).
    Returns the written paths.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    out = model(poses.to(model.dtype))
    written = []
    for i, t in enumerate(frames):
        K, R, tt = take.cameras.stack(take.camera_frames(t), dtype=model.dtype)
        images = take.frames(t)  # (C, H, W, 3)
        H, W = images.shape[1:3]
        C = images.shape[0]
        verts = out.vertices[i : i + 1]
        fr = rasterize(verts, model.faces, K, R[None], tt[None], torch.zeros(C, 2, dtype=torch.long), (H, W))
        # headlight: each camera's backward axis (-z of the camera in world)
        light = -R[:, 2, :][None]
        shade = shade_lambert(fr, verts, light_dir=light)[0].numpy()  # (C, H, W, 3)
        mask = fr.mask[0].numpy()[..., None]
        tint = np.array([0.55, 0.75, 1.0], np.float32)
        uv_model, depth = project(out.keypoints[i][None], K, R, tt)  # (C, 17, 2)
        for c, name in enumerate(take.names):
            img = images[c].astype(np.float32) / 255.0
            blended = np.where(mask[c], (1 - alpha) * img + alpha * shade[c] * tint, img)
            bgr = cv2.cvtColor((blended * 255).clip(0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR)
            pts = uv_model[c].numpy()
            _draw_skeleton(bgr, pts, (depth[c] > 0).numpy(), (40, 40, 230))
            if detections is not None:
                _draw_skeleton(bgr, detections[0][i, c], detections[1][i, c] >= 0.3, (60, 200, 60))
            cv2.putText(bgr, f"{name} t={t}", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
            path = out_dir / f"{name}_{int(t):06d}.png"
            cv2.imwrite(str(path), bgr)
            written.append(path)
    return written


def _draw_skeleton(img: np.ndarray, pts: np.ndarray, ok: np.ndarray, color: tuple[int, int, int]) -> None:
    """Lines between COCO-17 keypoints (17, 2) where both ends are ``ok``, and the points."""
    p = np.round(pts).astype(np.int64)
    for a, b in LIMBS:
        if ok[a] and ok[b]:
            cv2.line(img, tuple(map(int, p[a])), tuple(map(int, p[b])), color, 1, cv2.LINE_AA)
    for k in range(len(p)):
        if ok[k]:
            cv2.circle(img, tuple(map(int, p[k])), 2, color, -1, cv2.LINE_AA)
