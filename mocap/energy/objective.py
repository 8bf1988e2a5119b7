"""E_opt of the paper (section 4.1): sum_m E_mv + lambda sum_(m != n) E_vv, with lambda = 0.3.

Every term is switchable, weighted and replaceable from :class:`EnergyConfig`: the model-view and
view-view implementations are looked up by name in registries (:func:`register_term`), and extra
terms (name -> weight) can be added, so experiments compare energy variants without code changes.

Two entry points:

* :func:`energy_opt` takes rasterizer outputs (face ids, 3D points) as inputs: testable without a
  rasterizer and usable with any;
* :class:`PoseEnergy` takes mesh vertices (B, V, 3), rasterizes them with ``renderers.rasterize``
  (or a given function of the same signature) and times the two halves.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, NamedTuple

import torch

from mocap.appearance.images import cfg_field
from mocap.body.topology import TriangleNeighbourhood, check_faces, triangle_neighbourhood
from mocap.energy.covered import Covered, covered_pixels
from mocap.energy.model_view import foreground_distance, model_view_covered
from mocap.energy.observation import FrameObservation
from mocap.energy.view_view import HopTest, view_view_energy
from mocap.errors import ConfigError, InputError

__all__ = [
    "EnergyConfig",
    "EnergyContext",
    "EnergyTerms",
    "PoseEnergy",
    "energy_opt",
    "register_term",
    "registered_terms",
]


@dataclasses.dataclass
class EnergyConfig:
    """The optimized energy E_opt (paper eqs. 6, 7 and section 4.1)."""

    use_model_view: bool = cfg_field(True, "include the model-view term, eq. (6)", "paper")
    use_view_view: bool = cfg_field(True, "include the view-view term, eq. (7)", "paper")
    weight_model_view: float = cfg_field(1.0, "weight of sum_m E_mv", "paper")
    lambda_vv: float = cfg_field(0.3, "weight lambda of sum_(m,n) E_vv", "paper")
    model_view: str = cfg_field("paper", "model-view implementation (registry name)", "chosen")
    view_view: str = cfg_field("paper", "view-view implementation: 'paper' or 'colour_only' (no geodesic test)", "chosen")
    extra_terms: dict[str, float] = cfg_field({}, "further registered terms, name -> weight", "chosen")
    background: str = cfg_field("grid", "'grid': psi_b from the background model; 'none': psi_b = tau (Fig. 11)", "paper")
    tau: float = cfg_field(1.0, "cap of every colour distance", "paper")
    geodesic_hops: int = cfg_field(5, "view-view: triangles within this many hops are the same surface", "paper")
    geodesic_adjacency: str = cfg_field("edge", "hops across shared 'edge's or shared 'vertex'es", "chosen")

    def check(self) -> "EnergyConfig":
        if self.background not in ("grid", "none"):
            raise ConfigError(f"energy background must be 'grid' or 'none', got {self.background!r}")
        if self.geodesic_adjacency not in ("edge", "vertex"):
            raise ConfigError(f"energy geodesic_adjacency must be 'edge' or 'vertex', got {self.geodesic_adjacency!r}")
        if self.tau <= 0:
            raise ConfigError(f"energy tau must be > 0, got {self.tau}")
        if not 0 <= self.geodesic_hops <= 255:
            raise ConfigError(f"energy geodesic_hops must be in [0, 255], got {self.geodesic_hops}")
        for kind, name in (("model_view", self.model_view), ("view_view", self.view_view)):
            if name not in _REGISTRY[kind]:
                raise ConfigError(f"unknown {kind} term {name!r}; known: {sorted(_REGISTRY[kind])}")
        for name in self.extra_terms:
            if name not in _REGISTRY["extra"]:
                raise ConfigError(f"unknown extra energy term {name!r}; known: {sorted(_REGISTRY['extra'])}")
        return self


class EnergyContext:
    """What a term sees: the rasterizer outputs of a batch of poses and the frame's observation.

    face_idx (B, C, H, W) long; points (B, C, H, W, 3) or None; verts (B, V, 3) or None;
    obs: FrameObservation; config; hop_test: the geodesic membership test; psi_b (C, H, W) after
    the ``background`` switch. ``covered`` (the covered valid pixels, listed once) and psi_f
    (B, C, H, W) are computed on first use and shared by the terms.
    """

    def __init__(self, face_idx, points, obs: FrameObservation, config: EnergyConfig, hop_test: HopTest | None, verts=None):
        self.face_idx = face_idx
        self.points = points
        self.verts = verts
        self.obs = obs
        self.config = config
        self.hop_test = hop_test
        self.psi_b = obs.psi_b if config.background == "grid" else torch.full_like(obs.psi_b, config.tau)
        self._psi_f: torch.Tensor | None = None
        self._covered: Covered | None = None

    @property
    def covered(self) -> Covered:
        if self._covered is None:
            self._covered = covered_pixels(self.face_idx, self.obs.valid)
        return self._covered

    @property
    def psi_f(self) -> torch.Tensor:
        if self._psi_f is None:
            self._psi_f = foreground_distance(self.face_idx, self.obs.features, self.obs.fg_weights, self.config.tau)
        return self._psi_f


class EnergyTerms(NamedTuple):
    """total (B,); model_view (B, C) or None; view_view (B, C, C) or None; extras {name: (B,)}."""

    total: torch.Tensor
    model_view: torch.Tensor | None
    view_view: torch.Tensor | None
    extras: dict[str, torch.Tensor]


_REGISTRY: dict[str, dict[str, Callable[[EnergyContext], torch.Tensor]]] = {"model_view": {}, "view_view": {}, "extra": {}}


def register_term(kind: str, name: str, fn: Callable[[EnergyContext], torch.Tensor]) -> None:
    """Register an energy term. kind 'model_view': fn(ctx) -> (B, C); 'view_view': -> (B, C, C);
    'extra': -> (B,). Configs then select it by name."""
    if kind not in _REGISTRY:
        raise ConfigError(f"unknown energy term kind {kind!r}; known: {sorted(_REGISTRY)}")
    _REGISTRY[kind][name] = fn


def registered_terms() -> dict[str, list[str]]:
    """Names of the registered terms per kind."""
    return {k: sorted(v) for k, v in _REGISTRY.items()}


def _mv_paper(ctx: EnergyContext) -> torch.Tensor:
    o = ctx.obs
    return model_view_covered(ctx.covered, o.features, o.fg_weights, ctx.psi_b, o.valid, ctx.config.tau)


def _vv(ctx: EnergyContext, test: Callable) -> torch.Tensor:
    if ctx.points is None:
        raise InputError("the view-view term needs the 3D points under the pixels")
    o = ctx.obs
    return view_view_energy(ctx.points, ctx.face_idx, o.colours, o.valid, o.K, o.R, o.t, o.origin, o.stride, test,
                            ctx.config.tau, ctx.covered)


def _vv_paper(ctx: EnergyContext) -> torch.Tensor:
    if ctx.hop_test is None:
        raise InputError("the view-view term needs the mesh's triangle neighbourhood (faces)")
    return _vv(ctx, ctx.hop_test)


def _vv_colour_only(ctx: EnergyContext) -> torch.Tensor:
    return _vv(ctx, HopTest(None, None, ctx.obs.n_faces))


register_term("model_view", "paper", _mv_paper)
register_term("view_view", "paper", _vv_paper)
register_term("view_view", "colour_only", _vv_colour_only)


def make_hop_test(faces: torch.Tensor | None, config: EnergyConfig, neighbourhood: TriangleNeighbourhood | None = None) -> HopTest | None:
    """The geodesic test the config asks for (None when the view-view term is off or has no faces)."""
    if not config.use_view_view or config.view_view != "paper":
        return None
    if neighbourhood is None:
        if faces is None:
            return None
        neighbourhood = triangle_neighbourhood(faces, config.geodesic_hops, config.geodesic_adjacency)
    return HopTest(neighbourhood, config.geodesic_hops)


def energy_opt(
    face_idx: torch.Tensor,
    points: torch.Tensor | None,
    obs: FrameObservation,
    config: EnergyConfig | None = None,
    hop_test: HopTest | None = None,
    verts: torch.Tensor | None = None,
) -> EnergyTerms:
    """E_opt (B,) of B poses from their rasterizer outputs.

    face_idx (B, C, H, W) long (-1 = no triangle); points (B, C, H, W, 3) the world points under
    the pixels (needed by the view-view term); obs: the frame's FrameObservation; hop_test: the
    geodesic test (see :func:`make_hop_test`); verts (B, V, 3) for extra terms that want them.
    """
    cfg = (config or EnergyConfig()).check()
    obs.check_fragments(face_idx)
    ctx = EnergyContext(face_idx, points, obs, cfg, hop_test, verts)
    b = face_idx.shape[0]
    total = torch.zeros(b, dtype=obs.colours.dtype, device=face_idx.device)
    mv = vv = None
    if cfg.use_model_view:
        mv = _REGISTRY["model_view"][cfg.model_view](ctx)
        total = total + cfg.weight_model_view * mv.sum(1)
    if cfg.use_view_view:
        vv = _REGISTRY["view_view"][cfg.view_view](ctx)
        total = total + cfg.lambda_vv * vv.sum((1, 2))
    extras = {}
    for name, weight in cfg.extra_terms.items():
        extras[name] = _REGISTRY["extra"][name](ctx)
        total = total + weight * extras[name]
    return EnergyTerms(total, mv, vv, extras)


class PoseEnergy:
    """E_opt of a batch of mesh poses against one frame: rasterize, then :func:`energy_opt`.

    faces (F, 3) long; obs: the frame's observation; rasterize / points_under_pixels: functions
    with the signatures of ``renderers.rasterize`` / ``renderers.points_under_pixels`` (default:
    those of the ``renderers`` package). ``timings`` accumulates seconds spent rasterizing
    ('raster') and in the energy ('energy') and the number of pose evaluations ('poses').
    """

    def __init__(
        self,
        faces: torch.Tensor,
        obs: FrameObservation,
        config: EnergyConfig | None = None,
        neighbourhood: TriangleNeighbourhood | None = None,
        rasterize: Callable | None = None,
        points_under_pixels: Callable | None = None,
    ) -> None:
        self.faces = check_faces(faces)
        self.config = (config or EnergyConfig()).check()
        if self.faces.shape[0] != obs.n_faces:
            raise InputError(f"faces has {self.faces.shape[0]} triangles but the foreground models have {obs.n_faces}")
        self.obs = obs
        self.hop_test = make_hop_test(self.faces, self.config, neighbourhood)
        if rasterize is None or points_under_pixels is None:
            import renderers  # the project's rasterizer; imported late so energy_opt works without it

            rasterize = rasterize or renderers.rasterize
            points_under_pixels = points_under_pixels or renderers.points_under_pixels
        self._rasterize = rasterize
        self._points = points_under_pixels
        self.timings = {"raster": 0.0, "energy": 0.0, "poses": 0}

    def fragments(self, verts: torch.Tensor):
        """Rasterizer fragments of verts (B, V, 3) on the observation's windows."""
        o = self.obs
        return self._rasterize(verts, self.faces, o.K, o.R, o.t, o.origin, size=o.size, stride=o.stride)

    @torch.no_grad()
    def __call__(self, verts: torch.Tensor) -> EnergyTerms:
        """E_opt of verts (B, V, 3)."""
        if verts.ndim != 3 or verts.shape[-1] != 3:
            raise InputError(f"verts must have shape (B, V, 3), got {tuple(verts.shape)}")
        t0 = time.perf_counter()
        frags = self.fragments(verts)
        need_points = self.config.use_view_view
        points = self._points(frags, verts, self.faces) if need_points else None
        t1 = time.perf_counter()
        out = energy_opt(frags.face_idx, points, self.obs, self.config, self.hop_test, verts)
        t2 = time.perf_counter()
        self.timings["raster"] += t1 - t0
        self.timings["energy"] += t2 - t1
        self.timings["poses"] += int(verts.shape[0])
        return out
