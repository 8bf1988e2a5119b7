"""Rendering a take's frames: actor and set in one batched rasterization, textured and lit.

For a batch of B timeline frames seen by C cameras, the posed actor (anny's full mesh) and the
static set are concatenated into one mesh and rasterized in one call of
:func:`renderers.rasterize.rasterize` (B x C views). Per visible pixel: the actor's albedo from
its interpolated rest position and regions (:mod:`mocap.synth.appearance`), the set's from its
materials' mip-mapped photographs (:mod:`mocap.synth.textures`), the sky from the view ray.
Shading is Lambert with sun, sky and flash (:mod:`mocap.synth.light`); the actor's cast shadow
(on the ground and on itself) comes from a shadow map rasterized from the sun, one view per frame.

Images are rendered undistorted on a canvas a little larger than the video frame (``origin``
negative), so that the sensor stage can apply the lens distortion with a remap.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from mocap.synth.appearance import ActorLook
from mocap.synth.light import Lighting, shade
from mocap.synth.scene import Scene, sky_colour
from renderers.rasterize import rasterize

SHADOW_MAP = 768
SHADOW_EXTENT = 6.0  # metres covered by the shadow map around the actor
SHADOW_DIST = 40.0


class Canvas(NamedTuple):
    """The undistorted rectangle rendered per camera: origin (C, 2) int, size (H, W), supersampling."""

    origin: torch.Tensor
    size: tuple[int, int]
    supersample: int


class Frames(NamedTuple):
    """radiance (B, C, H, W, 3) linear; actor (B, C, H, W) bool; depth (B, C, H, W)."""

    radiance: torch.Tensor
    actor: torch.Tensor
    depth: torch.Tensor


def vertex_normals(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Area-weighted vertex normals. verts (B, N, 3), faces (F, 3) -> (B, N, 3) unit."""
    tri = verts[:, faces]  # (B, F, 3, 3)
    fn = torch.linalg.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])
    n = torch.zeros_like(verts)
    for k in range(3):
        n.index_add_(1, faces[:, k], fn)
    return n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def supersampled_K(K: torch.Tensor, s: int) -> torch.Tensor:
    """Intrinsics of an image s times larger (pixel centres: u' = s u + (s - 1) / 2)."""
    Ks = K.clone()
    Ks[..., 0, :] *= s
    Ks[..., 1, :] *= s
    Ks[..., 0, 2] += (s - 1) / 2
    Ks[..., 1, 2] += (s - 1) / 2
    Ks[..., 2, :] = K[..., 2, :]
    return Ks


class TakeRenderer:
    """Renders batches of frames of one take.

    Args:
        scene: the static set; actor_faces (Fa, 3) of the full anny mesh; look: its appearance;
        light: per-frame lighting; K: (C, 3, 3) pinhole intrinsics of the videos; canvas: the
        rectangle rendered per camera (in video pixels, before supersampling).
    """

    def __init__(self, scene: Scene, actor_faces: torch.Tensor, look: ActorLook, light: Lighting,
                 K: torch.Tensor, canvas: Canvas):
        self.scene = scene
        self.look = look
        self.light = light
        self.Fa = int(actor_faces.shape[0])
        self.actor_faces = actor_faces.long()
        self.N = int(look.attributes.shape[0])
        self.faces = torch.cat([self.actor_faces, scene.faces + self.N])
        s = canvas.supersample
        self.K = supersampled_K(K.float(), s)
        self.origin = canvas.origin.long() * s
        self.size = (canvas.size[0] * s, canvas.size[1] * s)
        self.C = int(K.shape[0])
        # camera-frame ray (z = 1) through every canvas pixel: (C, H * W, 3)
        H, W = self.size
        jj = torch.arange(W, dtype=torch.float32)
        ii = torch.arange(H, dtype=torch.float32)
        org = self.origin.float()
        pix = torch.stack(torch.broadcast_tensors(
            jj[None, None, :] + org[:, 0, None, None], ii[None, :, None] + org[:, 1, None, None],
            torch.ones(1, 1, 1)), -1)  # (C, H, W, 3)
        self.rays_cam = torch.einsum("cij,chwj->chwi", torch.linalg.inv(self.K), pix).reshape(self.C, H * W, 3)

    # ------------------------------------------------------------------ shadow map
    def _sun_cameras(self, centres: torch.Tensor, ks: list[int]):
        d = torch.as_tensor(np.stack([self.light.sun_dir[k] for k in ks]), dtype=torch.float32)  # (B, 3)
        eye = centres + SHADOW_DIST * d
        f = -d
        x = torch.linalg.cross(f, torch.tensor([0.0, 0.0, 1.0]).expand_as(f))
        x = x / x.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        y = torch.linalg.cross(f, x)
        R = torch.stack([x, y, f], dim=1)  # (B, 3, 3)
        t = -(R @ eye[..., None])[..., 0]
        foc = SHADOW_MAP / 2 / (SHADOW_EXTENT / 2 / SHADOW_DIST)
        K = torch.tensor([[foc, 0, (SHADOW_MAP - 1) / 2], [0, foc, (SHADOW_MAP - 1) / 2], [0, 0, 1.0]])
        return K, R, t

    def shadow_maps(self, actor: torch.Tensor, ks: list[int]):
        """Depth maps of the actor seen from the sun, one per frame: (B, S, S) and the cameras."""
        B = actor.shape[0]
        centres = actor.mean(1)
        self._centres = centres
        K, R, t = self._sun_cameras(centres, ks)
        fr = rasterize(actor, self.actor_faces, K[None].expand(B, 1, 3, 3), R[:, None], t[:, None],
                       torch.zeros(1, 2, dtype=torch.long), (SHADOW_MAP, SHADOW_MAP), cull_backfaces=False)
        return fr.depth[:, 0], K, R, t

    def sun_visibility(self, points: torch.Tensor, b: torch.Tensor, maps, bias: float = 0.03) -> torch.Tensor:
        """(P,) fraction of 4 shadow-map taps that see the sun from world points (P, 3) of frames b."""
        depth, K, R, t = maps
        vis = torch.ones(points.shape[0])
        for bv in torch.unique(b).tolist():
            sel = (b == bv).nonzero().squeeze(1)
            pc = points[sel] @ R[bv].T + t[bv]
            u = K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2]
            v = K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]
            # only points whose sun ray passes through the map can be shadowed by the actor
            inmap = ((u > -2) & (u < SHADOW_MAP + 1) & (v > -2) & (v < SHADOW_MAP + 1)).nonzero().squeeze(1)
            if inmap.numel() == 0:
                continue
            sel, pc, u, v = sel[inmap], pc[inmap], u[inmap], v[inmap]
            # rotated-grid taps, nearest texel each (a comparison per tap: percentage closer filtering)
            du = torch.tensor([-0.6, 0.2, 0.6, -0.2])
            dv = torch.tensor([-0.2, -0.6, 0.2, 0.6])
            gx = (u[None] + du[:, None] + 0.5) / SHADOW_MAP * 2 - 1
            gy = (v[None] + dv[:, None] + 0.5) / SHADOW_MAP * 2 - 1
            grid = torch.stack([gx, gy], -1)[None]  # (1, 4, P, 2)
            dm = depth[bv][None, None].nan_to_num(posinf=1e9)
            d = torch.nn.functional.grid_sample(dm, grid, mode="nearest", padding_mode="border",
                                                align_corners=False)[0, 0]  # (4, P)
            inside = (gx.abs() < 1) & (gy.abs() < 1)
            lit = (pc[:, 2][None] <= d + bias) | ~inside
            vis[sel] = lit.float().mean(0)
        return vis

    # ------------------------------------------------------------------ frames
    @torch.no_grad()
    def render(self, actor: torch.Tensor, R: torch.Tensor, t: torch.Tensor, ks: list[int]) -> Frames:
        """Render B frames.

        Args:
            actor: (B, N, 3) posed full actor mesh; R (B, C, 3, 3), t (B, C, 3) world-to-camera;
            ks: the lighting index of every frame (B,).
        """
        B, C = actor.shape[0], self.C
        sc = self.scene
        verts = torch.cat([actor.float(), sc.vertices[None].expand(B, -1, -1)], 1)
        fr = rasterize(verts, self.faces, self.K[None].expand(B, C, 3, 3), R.float(), t.float(),
                       self.origin, self.size)
        H, W = fr.face_idx.shape[-2:]
        HW = H * W
        face = fr.face_idx.reshape(-1)
        bary = fr.bary.reshape(-1, 3)
        P = face.shape[0]
        out = torch.zeros(P, 3)
        # world direction (unnormalised, camera z = 1) of every pixel's ray: (B * C * H * W, 3)
        rays = torch.einsum("bcji,cpj->bcpi", R.float(), self.rays_cam).reshape(-1, 3)

        def frame_of(sel: torch.Tensor) -> torch.Tensor:
            return sel // (C * HW)

        def cam_of(sel: torch.Tensor) -> torch.Tensor:
            return (sel // HW) % C

        maps = self.shadow_maps(actor.float(), ks)
        normals_actor = vertex_normals(actor.float(), self.actor_faces)  # (B, N, 3)
        kk = torch.as_tensor(ks)

        # --- actor pixels
        act = ((face >= 0) & (face < self.Fa)).nonzero().squeeze(1)
        if act.numel():
            fv = self.actor_faces[face[act]]  # (P, 3)
            w = bary[act]
            b = frame_of(act)
            attrs = (self.look.attributes[fv] * w[..., None]).sum(1)
            pos = (actor.float()[b[:, None], fv] * w[..., None]).sum(1)
            nrm = (normals_actor[b[:, None], fv] * w[..., None]).sum(1)
            nrm = nrm / nrm.norm(dim=-1, keepdim=True).clamp_min(1e-9)
            vis = self.sun_visibility(pos, b, maps)
            alb = self.look.albedo(attrs)
            out[act] = self._shade_by_frame(alb, nrm, pos, vis, kk[b])

        # --- set pixels
        st = (face >= self.Fa).nonzero().squeeze(1)
        if st.numel():
            sf = face[st] - self.Fa
            fv = sc.faces[sf]
            w = bary[st]
            b = frame_of(st)
            uv = (sc.uv[fv] * w[..., None]).sum(1)
            pos = (sc.vertices[fv] * w[..., None]).sum(1)
            nrm = sc.face_normal[sf]
            ray = rays[st]
            cos = ((nrm * ray).sum(-1) / ray.norm(dim=-1)).abs().clamp_min(0.05)
            depth = fr.depth.reshape(-1)[st]
            foot = depth / self.K[cam_of(st), 0, 0] / cos.sqrt()
            alb = torch.zeros(st.shape[0], 3)
            mat = sc.face_material[sf]
            for m in torch.unique(mat).tolist():
                sel = (mat == m).nonzero().squeeze(1)
                M = sc.materials[m]
                q = uv[sel] / torch.tensor(M.macro_m)
                col = M.macro.sample(q, foot[sel])
                if M.detail is not None and M.detail_mix > 0:
                    # beyond a few texels per pixel the detail layer averages out to its mean
                    near = (foot[sel] * M.detail.texels_per_metre < 6.0).nonzero().squeeze(1)
                    ns = sel[near]
                    dcol = M.detail.sample(uv[ns] / M.detail_m, foot[ns])
                    col[near] = col[near] * (dcol / float(M.detail.levels[-1].mean())).clamp_min(0) ** M.detail_mix
                alb[sel] = col.clamp(0, 1)
            vis = self.sun_visibility(pos, b, maps)
            out[st] = self._shade_by_frame(alb, nrm, pos, vis, kk[b])

        # --- sky
        sky = (face < 0).nonzero().squeeze(1)
        if sky.numel():
            col = sky_colour(sc, rays[sky])
            lev = torch.as_tensor(self._sky_level(), dtype=torch.float32)[kk[frame_of(sky)]]
            out[sky] = col * lev[:, None]

        radiance = out.view(B, C, H, W, 3)
        actor_mask = ((fr.face_idx >= 0) & (fr.face_idx < self.Fa))
        return Frames(radiance, actor_mask, fr.depth)

    def _sky_level(self) -> np.ndarray:
        """Sky radiance scale per lighting frame: follows the sun and sky light, not the flash."""
        L = self.light
        return 3.0 * L.sky.mean(1) / 0.37 * 0.6 + 0.4 * L.sun.mean(1)

    def _shade_by_frame(self, alb, nrm, pos, vis, k: torch.Tensor) -> torch.Tensor:
        out = torch.empty_like(alb)
        for kv in torch.unique(k).tolist():
            sel = (k == kv).nonzero().squeeze(1)
            out[sel] = shade(self.light, kv, alb[sel], nrm[sel], pos[sel], vis[sel])
        return out
