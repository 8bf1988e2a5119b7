"""``OUT/overlays/NAME.mp4``: the tracked mesh and skeleton drawn over each input video.

For every tracked timeline frame t and camera, the camera at its video frame ``t + offset``
projects the mesh (with the camera's lens distortion, since the overlay sits on the raw video).
Visible triangles are found per pixel as a face-id image, by a painter's algorithm (front-facing
triangles filled far to near with ``cv2.fillConvexPoly``, the default) or by the project's
rasterizer (pinhole, then warped through the distortion); the mesh is then alpha-blended in a flat-shaded
colour, its silhouette outlined, and the skeleton drawn as lines between joints.
"""

from __future__ import annotations

import importlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm import tqdm

from mocap.body.skeleton import JOINTS, SEGMENTS
from mocap.cameras import Camera, CameraSet, undistort_points
from mocap.errors import InputError
from mocap.results.video import VideoWriter, read_frames, video_info

VIDEO_EXTENSIONS = (".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm", ".MP4", ".MOV")
ZNEAR = 0.01  # metres: triangles closer to the camera than this are not drawn


@dataclass(frozen=True)
class OverlayStyle:
    """Colours are BGR. alpha: opacity of the mesh fill; thickness 0 scales with the image."""

    mesh: tuple[int, int, int] = (235, 170, 70)
    outline: tuple[int, int, int] = (255, 255, 255)
    bones: tuple[int, int, int] = (40, 220, 255)
    alpha: float = 0.45
    thickness: int = 0


def joint_parents() -> np.ndarray:
    """(J,) parent of each output joint (-1 for the root): the proximal joint of its segment.

    A joint carried by segment s hangs from the joint where s starts (e.g. the elbow, carried
    by the upper arm, from the shoulder); a segment's own start joint hangs from its parent's.
    """
    point_joint = {j[2]: i for i, j in enumerate(JOINTS)}
    seg = {s[0]: s for s in SEGMENTS}
    parents = []
    for i, (_, carrier, point) in enumerate(JOINTS):
        s = seg[carrier]
        if point == s[3]:  # the segment's own start: go to the parent segment's start
            s = seg[s[1]] if s[1] is not None else None
        parents.append(-1 if s is None else point_joint[s[3]])
    return np.asarray(parents, dtype=np.int64)


def mesh_orientation(vertices: np.ndarray, faces: np.ndarray) -> float:
    """+1 if the faces wind counter-clockwise seen from outside (positive volume), else -1."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return 1.0 if np.einsum("fi,fi->", a, np.cross(b, c)) >= 0 else -1.0


def face_shading(xc: np.ndarray, faces: np.ndarray, orientation: float) -> tuple[np.ndarray, np.ndarray]:
    """Front-facing mask (F,) and Lambert-like shade (F,) in [0.35, 1] from camera coordinates.

    xc: (V, 3) vertices in camera coordinates; the light sits at the camera.
    """
    a, b, c = (xc[faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a) * orientation
    centre = (a + b + c) / 3.0
    cosv = -np.einsum("fi,fi->f", n, centre) / (
        np.linalg.norm(n, axis=1) * np.linalg.norm(centre, axis=1) + 1e-12
    )
    front = cosv > 0
    return front, 0.35 + 0.65 * np.clip(cosv, 0.0, 1.0)


def face_ids_painter(uv: np.ndarray, depth: np.ndarray, faces: np.ndarray, front: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Visible face per pixel by the painter's algorithm.

    uv (V, 2) pixels (distorted, as on the video); depth (V,) camera z; faces (F, 3);
    front (F,) faces to draw; size (H, W) -> (H, W) int32 face index, -1 where none.
    """
    H, W = size
    ids = np.full((H, W), -1, dtype=np.int32)
    fd = depth[faces]  # (F, 3)
    fuv = uv[faces]  # (F, 3, 2)
    lim = 4.0 * max(H, W)  # distortion far outside the image is meaningless
    ok = front & (fd > ZNEAR).all(1) & (np.abs(fuv) < lim).all((1, 2))
    lo, hi = fuv.min(1), fuv.max(1)
    ok &= (hi[:, 0] >= 0) & (lo[:, 0] < W) & (hi[:, 1] >= 0) & (lo[:, 1] < H)
    idx = np.nonzero(ok)[0]
    idx = idx[np.argsort(-fd[idx].mean(1), kind="stable")]  # far to near
    pts = np.round(fuv[idx] * 16.0).astype(np.int32)  # 4 bits of sub-pixel precision
    for f, p in zip(idx.tolist(), pts):
        cv2.fillConvexPoly(ids, p, f, lineType=cv2.LINE_8, shift=4)
    return ids


def rasterizer():
    """The project's batched rasterizer ``renderers.rasterize.rasterize`` if present, else None."""
    try:
        module = importlib.import_module("renderers.rasterize")
    except ImportError:
        return None
    return getattr(module, "rasterize", None)


class _RasterLayer:
    """Face ids by the rasterizer for one camera: pinhole raster on the undistorted grid that
    covers the image, looked up at each video pixel's undistorted position."""

    def __init__(self, cam: Camera, faces: torch.Tensor, orientation: float) -> None:
        # The rasterizer culls faces that are not counter-clockwise from outside; flipping the
        # winding of an inward mesh keeps the face ids.
        self.cam = cam
        self.faces = faces if orientation > 0 else faces[:, [0, 2, 1]]
        H, W = cam.height, cam.width
        if cam.has_distortion:
            v, u = np.mgrid[0:H, 0:W].astype(np.float64)
            grid = torch.from_numpy(np.stack([u, v], -1).reshape(-1, 2))
            und = undistort_points(grid, cam.K, cam.dist).numpy().reshape(H, W, 2)
            x0, y0 = np.floor(und.reshape(-1, 2).min(0)).astype(int) - 1
            x1, y1 = np.ceil(und.reshape(-1, 2).max(0)).astype(int) + 2
            self.origin = torch.tensor([[x0, y0]], dtype=torch.long)
            self.size = (int(y1 - y0), int(x1 - x0))
            self.map = ((und[..., 0] - x0).astype(np.float32), (und[..., 1] - y0).astype(np.float32))
        else:
            self.origin = torch.zeros(1, 2, dtype=torch.long)
            self.size = (H, W)
            self.map = None

    def __call__(self, verts: torch.Tensor, vf: int) -> np.ndarray:
        R, t = self.cam.pose_at(vf)
        frag = rasterizer()(
            verts[None].float(), self.faces, self.cam.K[None].float(), R[None].float(), t[None].float(),
            self.origin, size=self.size, stride=1, znear=ZNEAR,
        )
        ids = frag.face_idx[0, 0].cpu().numpy().astype(np.int32)
        if self.map is None:
            return ids
        out = cv2.remap(ids.astype(np.float32), *self.map, cv2.INTER_NEAREST,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)
        return out.astype(np.int32)


def draw_overlay(
    image: np.ndarray,
    face_ids: np.ndarray,
    shade: np.ndarray,
    joints_uv: np.ndarray,
    joints_ok: np.ndarray,
    parents: np.ndarray,
    style: OverlayStyle = OverlayStyle(),
) -> np.ndarray:
    """Blend the mesh, its silhouette and the skeleton onto a BGR image (returns a new image).

    face_ids (H, W) int (-1 = none); shade (F,) per-face brightness; joints_uv (J, 2);
    joints_ok (J,) bool (in front of the camera); parents (J,).
    """
    out = image.copy()
    H, W = face_ids.shape
    th = style.thickness or max(1, round(min(H, W) / 360))
    mask = face_ids >= 0
    if mask.any():
        colour = shade[face_ids[mask], None] * np.asarray(style.mesh, dtype=np.float64)
        out[mask] = np.clip((1 - style.alpha) * out[mask] + style.alpha * colour, 0, 255).astype(np.uint8)
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, style.outline, th, cv2.LINE_AA)
    lim = 4.0 * max(H, W)
    ok = joints_ok & np.isfinite(joints_uv).all(1) & (np.abs(joints_uv) < lim).all(1)
    p = np.round(joints_uv * 16.0).astype(np.int64) if ok.any() else None
    for j, par in enumerate(parents.tolist()):
        if par >= 0 and ok[j] and ok[par]:
            cv2.line(out, tuple(p[par].tolist()), tuple(p[j].tolist()), style.bones, th + 1, cv2.LINE_AA, shift=4)
    for j in np.nonzero(ok)[0].tolist():
        cv2.circle(out, tuple(p[j].tolist()), 16 * (th + 2), style.bones, -1, cv2.LINE_AA, shift=4)
    return out


def find_videos(take_dir_or_videos, names: list[str]) -> dict[str, Path]:
    """NAME -> video path from a take folder (``TAKE/videos/NAME.*`` or ``DIR/NAME.*``) or a mapping."""
    if isinstance(take_dir_or_videos, Mapping):
        missing = [n for n in names if n not in take_dir_or_videos]
        if missing:
            raise InputError(f"no video given for camera '{missing[0]}'")
        return {n: Path(take_dir_or_videos[n]) for n in names}
    root = Path(take_dir_or_videos)
    folder = root / "videos" if (root / "videos").is_dir() else root
    out = {}
    for n in names:
        hits = [folder / f"{n}{ext}" for ext in VIDEO_EXTENSIONS if (folder / f"{n}{ext}").is_file()]
        if not hits:
            raise InputError(f"no video for camera '{n}' in {folder}")
        out[n] = hits[0]
    return out


def read_offsets(take_dir_or_videos, names: list[str], offsets: Mapping[str, int] | None) -> dict[str, int]:
    """Per-camera frame offsets: given, else TAKE/sync.json, else 0 (videos already in sync)."""
    if offsets is None:
        sync = None if isinstance(take_dir_or_videos, Mapping) else Path(take_dir_or_videos) / "sync.json"
        if sync is None or not sync.is_file():
            return {n: 0 for n in names}
        try:
            offsets = json.loads(sync.read_text())["offsets"]
        except (json.JSONDecodeError, KeyError, TypeError):
            raise InputError(f"{sync}: expected {{\"offsets\": {{NAME: frames}}}}") from None
    missing = [n for n in names if n not in offsets]
    if missing:
        raise InputError(f"no sync offset for camera '{missing[0]}'")
    return {n: int(offsets[n]) for n in names}


def write_overlays(
    out_dir: str | os.PathLike,
    take_dir_or_videos,
    cameras: CameraSet,
    vertices,
    faces,
    joints,
    frame_index,
    offsets: Mapping[str, int] | None = None,
    *,
    png_frames: int = 0,
    style: OverlayStyle = OverlayStyle(),
    renderer: str = "auto",
    progress: bool = True,
) -> dict[str, Path]:
    """Draw the tracked mesh and skeleton over every camera's video.

    Args:
        out_dir: the result folder; writes ``out_dir/overlays/NAME.mp4`` (H.264).
        take_dir_or_videos: the take folder (videos in ``videos/``) or a mapping NAME -> video.
        cameras: the calibration the videos were shot with (distortion is applied).
        vertices: (T, V, 3) tracked vertices, world metres (float16 allowed).
        faces: (F, 3) triangles. joints: (T, J, 3) tracked joints in JOINT_NAMES order.
        frame_index: (T,) timeline frame of each row.
        offsets: NAME -> video frame of timeline frame 0; default TAKE/sync.json or 0.
        png_frames: also save this many evenly spaced frames per camera as
            ``overlays/NAME/%06d.png`` (named by timeline frame).
        renderer: "painter" (cv2), "raster" (the project's z-buffer rasterizer, pinhole then
            warped through the distortion) or "auto". "auto" is the painter: on CPU it takes
            ~7 ms a 1080p frame against 0.05-0.4 s for the rasterizer, and it applies the lens
            distortion exactly per vertex; its per-face depth order only differs from a z-buffer
            where front-facing triangles overlap, which a half-transparent fill hides.
        progress: show a progress bar.
    Returns:
        NAME -> path of the written video.
    """
    verts = np.asarray(vertices.detach().cpu() if isinstance(vertices, torch.Tensor) else vertices, dtype=np.float64)
    faces_np = np.asarray(faces.cpu() if isinstance(faces, torch.Tensor) else faces, dtype=np.int64)
    jts = np.asarray(joints.detach().cpu() if isinstance(joints, torch.Tensor) else joints, dtype=np.float64)
    fidx = np.asarray(frame_index, dtype=np.int64).reshape(-1)
    T = fidx.shape[0]
    if verts.ndim != 3 or verts.shape[0] != T or verts.shape[2] != 3:
        raise InputError(f"vertices must have shape ({T}, V, 3), got {verts.shape}")
    if jts.ndim != 3 or jts.shape[0] != T or jts.shape[2] != 3:
        raise InputError(f"joints must have shape ({T}, J, 3), got {jts.shape}")
    if faces_np.ndim != 2 or faces_np.shape[1] != 3 or faces_np.min() < 0 or faces_np.max() >= verts.shape[1]:
        raise InputError(f"faces must be (F, 3) indices into {verts.shape[1]} vertices")
    if renderer not in ("auto", "painter", "raster"):
        raise InputError(f"renderer must be auto, painter or raster, got '{renderer}'")
    if renderer == "raster" and rasterizer() is None:
        raise InputError("renderer 'raster' asked for, but renderers.rasterize is not installed")
    use_raster = renderer == "raster"
    parents = joint_parents() if jts.shape[1] == len(JOINTS) else np.full(jts.shape[1], -1)
    orientation = mesh_orientation(verts[0], faces_np)
    names = cameras.names
    videos = find_videos(take_dir_or_videos, names)
    offs = read_offsets(take_dir_or_videos, names, offsets)
    overlay_dir = Path(out_dir) / "overlays"
    written: dict[str, Path] = {}

    bar = tqdm(total=T * len(names), desc="overlays", unit="frame", disable=not progress)
    try:
        for cam in cameras:
            w, h, fps, _ = video_info(videos[cam.name])
            if (w, h) != (cam.width, cam.height):
                cam = cam.resized(w, h)  # e.g. a calibration made on downscaled frames
            wanted = {int(t) + offs[cam.name]: row for row, t in enumerate(fidx)}
            pngs = set(np.linspace(0, T - 1, png_frames).round().astype(int).tolist()) if png_frames > 0 else set()
            layer = _RasterLayer(cam, torch.as_tensor(faces_np), orientation) if use_raster else None
            done = set()
            with VideoWriter(overlay_dir / f"{cam.name}.mp4", fps or cam.fps) as vw:
                for vf, image in read_frames(videos[cam.name], set(wanted)):
                    row = wanted[vf]
                    R, t = cam.pose_at(vf)
                    xc = verts[row] @ R.numpy().T + t.numpy()
                    front, shade = face_shading(xc, faces_np, orientation)
                    if layer is not None:
                        ids = layer(torch.from_numpy(verts[row]), vf)
                    else:
                        uv, depth = cam.project(torch.from_numpy(verts[row]), frame=vf)
                        ids = face_ids_painter(uv.numpy(), depth.numpy(), faces_np, front, (h, w))
                    juv, jd = cam.project(torch.from_numpy(jts[row]), frame=vf)
                    frame = draw_overlay(image, ids, shade, juv.numpy(), jd.numpy() > ZNEAR, parents, style)
                    vw.write(frame)
                    if row in pngs:
                        (overlay_dir / cam.name).mkdir(parents=True, exist_ok=True)
                        cv2.imwrite(str(overlay_dir / cam.name / f"{int(fidx[row]):06d}.png"), frame)
                    done.add(vf)
                    bar.update(1)
                if len(done) != len(wanted):
                    first = min(set(wanted) - done)
                    raise InputError(
                        f"video {videos[cam.name]} ends before video frame {first} "
                        f"(timeline frame {first - offs[cam.name]})"
                    )
            written[cam.name] = vw.path
    finally:
        bar.close()
    return written


def write_take_overlays(out_dir: str | os.PathLike, take, vertices, faces, joints, frame_index, **kwargs) -> dict[str, Path]:
    """:func:`write_overlays` for an opened :class:`~mocap.take.Take`: its videos, its raw
    (distorted) calibration, since the overlay sits on the raw video, and its sync offsets."""
    videos = {n: take.readers[n].path for n in take.names}
    return write_overlays(out_dir, videos, take.raw_cameras, vertices, faces, joints, frame_index,
                          take.offsets, **kwargs)
