"""The set around the actor: ground, walls, boxes, distant billboards, a far ring of facades, a sky.

Everything is one static triangle mesh (rendered in the same rasterizer call as the actor) with
per-vertex surface coordinates in metres and a material per face. Layout, from a seed and the
actor's path (so nothing stands between the handheld cameras, at most 6 m from the actor, and
the actor):

- the ground, tessellated finely near the path (the rasterizer drops triangles reaching behind a
  camera) and coarsely far away, textured with a non-repeating mix of grass, gravel and concrete
  photographs and a detail layer;
- two to four walls of photographed brick or plaster, 9 to 14 m from the path;
- boxes 7 to 11 m from every point of the path, one of them coloured like the actor's shirt and
  one wall panel like the trousers (the background/body ambiguity of Wang et al.'s Fig. 1c);
- large colour-photograph billboards 13 to 22 m away and a ring of facades at 45 m that closes
  the horizon; above them a sky with clouds, computed per pixel from the view direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mocap.synth.noise import ValueNoise, fbm
from mocap.synth.textures import COLOUR_PHOTOS, Texture, compose, photo_panel

RING_RADIUS = 45.0


@dataclass
class Material:
    """How a surface is coloured: macro texture over ``macro_m`` metres, optional repeating detail.

    colour(uv_m) = macro(uv_m / macro_m) * (detail(uv_m / detail_m) / mean(detail)) ** detail_mix
    """

    macro: Texture
    macro_m: tuple[float, float]
    detail: Texture | None = None
    detail_m: float = 2.0
    detail_mix: float = 0.0
    name: str = ""


@dataclass
class Scene:
    """Static set geometry.

    vertices (V, 3) float32, faces (F, 3) long (counter-clockwise seen from the front),
    uv (V, 2) surface coordinates in metres, face_material (F,) long, face_normal (F, 3),
    materials, sky parameters, and ``notes`` describing the layout.
    """

    vertices: torch.Tensor
    faces: torch.Tensor
    uv: torch.Tensor
    face_material: torch.Tensor
    face_normal: torch.Tensor
    materials: list[Material]
    sky_zenith: np.ndarray
    sky_horizon: np.ndarray
    cloud_noise: ValueNoise
    cloud_cover: float
    notes: list[str]


class _Builder:
    def __init__(self):
        self.v: list[np.ndarray] = []
        self.f: list[np.ndarray] = []
        self.uv: list[np.ndarray] = []
        self.mat: list[np.ndarray] = []
        self.n = 0

    def add(self, verts: np.ndarray, faces: np.ndarray, uv: np.ndarray, material: int) -> None:
        self.v.append(verts)
        self.f.append(faces + self.n)
        self.uv.append(uv)
        self.mat.append(np.full(len(faces), material))
        self.n += len(verts)

    def grid(self, origin, u_axis, v_axis, us: np.ndarray, vs: np.ndarray, material: int, uv0=(0.0, 0.0)) -> None:
        """A tessellated rectangle: points origin + u * u_axis + v * v_axis for u in us, v in vs.

        The front (counter-clockwise side) faces u_axis x v_axis; uv are (u, v) in metres.
        """
        u_axis, v_axis = np.asarray(u_axis, float), np.asarray(v_axis, float)
        U, Vv = np.meshgrid(us, vs, indexing="xy")
        pts = np.asarray(origin, float) + U[..., None] * u_axis + Vv[..., None] * v_axis
        nu, nv = len(us), len(vs)
        idx = np.arange(nu * nv).reshape(nv, nu)
        a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
        c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
        faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
        uv = np.stack([U.ravel() + uv0[0], Vv.ravel() + uv0[1]], 1)
        self.add(pts.reshape(-1, 3), faces, uv, material)

    def box(self, centre, size, yaw: float, material: int) -> None:
        """An axis-aligned (then yawed) box standing on the floor, faces outward, 0.5 m tiles."""
        sx, sy, sz = size
        c, s = np.cos(yaw), np.sin(yaw)
        ex, ey, ez = np.array([c, s, 0.0]), np.array([-s, c, 0.0]), np.array([0.0, 0.0, 1.0])
        base = np.asarray(centre, float)

        def ticks(length):
            return np.linspace(0, length, max(2, int(np.ceil(length / 0.5)) + 1))

        # (origin, u axis, v axis, u length, v length): u x v points outward
        sides = [
            (base - ex * sx / 2 - ey * sy / 2, ex, ez, sx, sz),  # -y side
            (base + ex * sx / 2 - ey * sy / 2, ey, ez, sy, sz),  # +x side
            (base + ex * sx / 2 + ey * sy / 2, -ex, ez, sx, sz),  # +y side
            (base - ex * sx / 2 + ey * sy / 2, -ey, ez, sy, sz),  # -x side
            (base - ex * sx / 2 - ey * sy / 2 + ez * sz, ex, ey, sx, sy),  # top
        ]
        for k, (o, u, v, lu, lv) in enumerate(sides):
            self.grid(o, u, v, ticks(lu), ticks(lv), material, uv0=(7.3 * k, 3.1 * k))

    def build(self):
        v = np.concatenate(self.v).astype(np.float32)
        f = np.concatenate(self.f).astype(np.int64)
        return v, f, np.concatenate(self.uv).astype(np.float32), np.concatenate(self.mat).astype(np.int64)


def _ground_ticks(lo: float, hi: float, fine: float = 0.5) -> np.ndarray:
    """Grid lines: every ``fine`` metres over [lo, hi], then growing steps out to the ring."""
    core = np.arange(lo, hi + 1e-9, fine)
    out_hi, out_lo = [], []
    step, x = fine, hi
    while x < RING_RADIUS + 8:
        step *= 1.35
        x += step
        out_hi.append(x)
    step, x = fine, lo
    while x > -RING_RADIUS - 8:
        step *= 1.35
        x -= step
        out_lo.append(x)
    return np.concatenate([out_lo[::-1], core, out_hi])


def _far_from_path(rng, path_xy: np.ndarray, rmin: float, rmax: float, tries: int = 200) -> np.ndarray | None:
    """A floor point whose distance to the nearest path point is in [rmin, rmax]."""
    centre = path_xy.mean(0)
    span = np.ptp(path_xy, axis=0).max() / 2
    for _ in range(tries):
        a = rng.uniform(0, 2 * np.pi)
        r = rng.uniform(rmin, rmax + span)
        p = centre + r * np.array([np.cos(a), np.sin(a)])
        d = np.linalg.norm(path_xy - p, axis=1).min()
        if rmin <= d <= rmax:
            return p
    return None


def build_scene(
    rng: np.random.Generator,
    path_xy: np.ndarray,
    shirt_rgb: np.ndarray,
    trousers_rgb: np.ndarray,
    keep_clear: float = 7.0,
) -> Scene:
    """Lay out and texture the set for an actor path (T, 2), from a seeded generator.

    ``keep_clear``: no box comes nearer than this to any path point (cameras stay within 6 m).
    """
    notes: list[str] = []
    mats: list[Material] = []

    def material(m: Material) -> int:
        mats.append(m)
        return len(mats) - 1

    greens = [(0.30, 0.45, 0.16), (0.36, 0.42, 0.20), (0.25, 0.38, 0.18)]
    browns = [(0.55, 0.45, 0.32), (0.50, 0.47, 0.42), (0.62, 0.58, 0.52)]
    # Ground: a large non-repeating mix (grass, gravel, concrete), with a repeating detail layer.
    lo = path_xy.min(0) - 14.0
    hi = path_xy.max(0) + 14.0
    ext = float(max(hi - lo))
    macro = compose(rng, ("grass", "gravel", "moon", "grass"), (1536, 1536), greens + browns, patch=192)
    detail = compose(rng, ("gravel", "grass"), (512, 512), [(1, 1, 1)], patch=128, contrast=1.3)
    g_mat = material(Material(Texture(macro, 1536 / ext), (ext, ext), Texture(detail, 512 / 2.5), 2.5, 0.6, "ground"))
    b = _Builder()
    xs = _ground_ticks(lo[0], hi[0])
    ys = _ground_ticks(lo[1], hi[1])
    b.grid((0, 0, 0), (1, 0, 0), (0, 1, 0), xs, ys, g_mat, uv0=(-lo[0], -lo[1]))
    notes.append(f"ground {ext:.0f} m textured area, {len(xs) * len(ys)} grid points")

    # Walls: brick or plaster, tinted, around the area.
    centre = path_xy.mean(0)
    span = float(np.ptp(path_xy, axis=0).max()) / 2
    wall_tints = [[(0.62, 0.30, 0.22), (0.55, 0.28, 0.20)], [(0.70, 0.66, 0.58)], [(0.52, 0.50, 0.47)],
                  [(0.75, 0.62, 0.38)], [(0.45, 0.52, 0.62)]]
    n_walls = int(rng.integers(2, 5))
    az0 = rng.uniform(0, 2 * np.pi)
    for k in range(n_walls):
        az = az0 + k * 2 * np.pi / n_walls + rng.uniform(-0.3, 0.3)
        dist = span + rng.uniform(9.0, 14.0)
        length = rng.uniform(10.0, 22.0)
        height = rng.uniform(2.5, 4.5)
        normal = -np.array([np.cos(az), np.sin(az), 0.0])  # faces the centre
        along = np.array([-normal[1], normal[0], 0.0])
        photos = ("brick",) if rng.random() < 0.6 else ("moon", "gravel", "brick")
        tints = wall_tints[int(rng.integers(0, len(wall_tints)))]
        tex = compose(rng, photos, (512, 1024), tints, patch=160)
        m = material(Material(Texture(tex, 1024 / 8.0), (8.0, 4.0), None, name="wall"))
        # along = z x normal, so along x z = normal: the wall's front faces the centre
        origin = np.array([*(centre - normal[:2] * dist), 0.0]) - along * length / 2
        b.grid(origin, along, (0, 0, 1), np.linspace(0, length, int(length / 2) + 2),
               np.linspace(0, height, 3), m, uv0=(rng.uniform(0, 8), 0.0))
    notes.append(f"{n_walls} walls")

    # Boxes, one of them the colour of the actor's shirt.
    n_boxes = int(rng.integers(4, 8))
    placed = 0
    for k in range(n_boxes):
        p = _far_from_path(rng, path_xy, keep_clear, keep_clear + 4.0)
        if p is None:
            continue
        size = (rng.uniform(0.5, 1.6), rng.uniform(0.5, 1.6), rng.uniform(0.5, 1.8))
        if k == 0:
            tex = compose(rng, ("gravel", "moon"), (256, 256), [tuple(shirt_rgb / max(shirt_rgb.mean(), 1e-3) * 0.5)],
                          patch=128, contrast=0.35)
            tex = tex / max(tex.mean(), 1e-3) * np.asarray(shirt_rgb, np.float32)
            name = "box_shirt_coloured"
        else:
            photos = (("brick", "gravel"), ("moon",), ("grass", "moon"), ("gravel",))[int(rng.integers(0, 4))]
            tint = tuple(rng.uniform(0.25, 0.85, 3))
            tex = compose(rng, photos, (256, 256), [tint], patch=128)
            name = "box"
        m = material(Material(Texture(np.clip(tex, 0, 1), 256 / 2.0), (2.0, 2.0), None, name=name))
        b.box((p[0], p[1], 0.0), size, rng.uniform(0, np.pi), m)
        placed += 1
    notes.append(f"{placed} boxes (one shirt-coloured)")

    # Billboards: real colour photographs, far, facing the area; one panel in the trousers' colour.
    n_boards = int(rng.integers(3, 6))
    photos = list(rng.permutation(COLOUR_PHOTOS))
    for k in range(n_boards):
        az = rng.uniform(0, 2 * np.pi)
        dist = span + rng.uniform(13.0, 22.0)
        width = rng.uniform(3.0, 6.0)
        height = width * rng.uniform(0.5, 0.8)
        lift = rng.uniform(0.5, 2.0)
        pos = centre + dist * np.array([np.cos(az), np.sin(az)])
        normal = np.array([*(centre - pos), 0.0])
        normal /= np.linalg.norm(normal)
        u = np.cross([0.0, 0.0, 1.0], normal)  # u x z = normal: front to the centre, u to the right
        if k == 0:
            tex = compose(rng, ("gravel", "grass"), (256, 512), [(1, 1, 1)], patch=128, contrast=0.4)
            img = np.clip(tex / max(tex.mean(), 1e-3) * np.asarray(trousers_rgb, np.float32), 0, 1)
            name = "panel_trousers_coloured"
        else:
            img = photo_panel(rng, photos[k % len(photos)], (256, int(256 * width / height)))
            name = f"billboard_{photos[k % len(photos)]}"
        img = img[::-1]  # v (texture rows) grows upward on the panel
        m = material(Material(Texture(np.ascontiguousarray(img), img.shape[1] / width), (width, height), None, name=name))
        origin = np.array([pos[0], pos[1], lift]) - u * width / 2
        b.grid(origin, u, (0, 0, 1), np.linspace(0, width, 4), np.linspace(0, height, 3), m)
    notes.append(f"{n_boards} billboards")

    # The far ring of facades closes the horizon beyond the ground.
    ring = compose(rng, ("brick", "moon", "brick", "gravel"), (512, 4096),
                   [(0.6, 0.55, 0.5), (0.5, 0.45, 0.4), (0.55, 0.3, 0.25), (0.4, 0.45, 0.5)], patch=192)
    circ = 2 * np.pi * RING_RADIUS
    ring_h = 9.0
    m = material(Material(Texture(ring, 4096 / circ), (circ, ring_h), None, name="ring"))
    n_seg = 96
    ang = np.linspace(0, 2 * np.pi, n_seg + 1)
    pts, uvs = [], []
    for z in (0.0, ring_h / 2, ring_h):
        for a in ang:
            pts.append([centre[0] + RING_RADIUS * np.cos(a), centre[1] + RING_RADIUS * np.sin(a), z])
            uvs.append([a * RING_RADIUS, z])
    pts, uvs = np.asarray(pts), np.asarray(uvs)
    idx = np.arange(len(pts)).reshape(3, n_seg + 1)
    aa, bb = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    cc, dd = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    # seen from inside: the front must face the centre, so wind (a, d, c), (a, c, b)
    faces = np.concatenate([np.stack([aa, dd, cc], 1), np.stack([aa, cc, bb], 1)])
    b.add(pts, faces, uvs, m)

    v, f, uv, fm = b.build()
    V = torch.as_tensor(v)
    Ft = torch.as_tensor(f)
    tri = V[Ft]
    n = torch.linalg.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    zenith = np.array([0.18, 0.32, 0.62]) * rng.uniform(0.8, 1.2)
    horizon = np.array([0.62, 0.70, 0.80]) * rng.uniform(0.85, 1.1)
    return Scene(V, Ft, torch.as_tensor(uv), torch.as_tensor(fm), n, mats, zenith, horizon,
                 ValueNoise(rng), float(rng.uniform(0.2, 0.6)), notes)


def sky_colour(scene: Scene, dirs: torch.Tensor) -> torch.Tensor:
    """Linear RGB of the sky seen along world directions (P, 3) -> (P, 3): gradient and clouds."""
    d = dirs / dirs.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    e = d[:, 2].clamp(0, 1)
    zen = torch.as_tensor(scene.sky_zenith, dtype=torch.float32)
    hor = torch.as_tensor(scene.sky_horizon, dtype=torch.float32)
    base = hor + (zen - hor) * e.sqrt()[:, None]
    # clouds on a plane 1 km up, seen through the ray
    h = 1000.0 / d[:, 2].clamp_min(0.02)
    q = torch.stack([d[:, 0] * h, d[:, 1] * h], -1) / 400.0
    c = fbm(scene.cloud_noise, q, octaves=5) * 0.5 + 0.5
    cover = ((c - (1 - scene.cloud_cover)) / 0.25).clamp(0, 1) * (e * 8).clamp(0, 1)
    cloud = torch.tensor([0.92, 0.93, 0.95]) * (0.75 + 0.25 * c)[:, None]
    return base + (cloud - base) * cover[:, None]
