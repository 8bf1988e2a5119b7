"""Interacting simulated annealing (ISA), the paper's global pose optimizer (section 4.2).

Gall, Rosenhahn, Seidel et al. ("Interacting and annealing particle filters", JMIV 2007;
"Clustered stochastic optimization for object recognition and pose estimation", 2007). A set of
N particles (poses of one body stage) is, per iteration k:

1. weighted, ``w_i ∝ exp(-beta_k E_i)``, with ONE batched call of the energy on all particles;
2. selected: particle i stays with probability ``w_i / max w``, else it is replaced by a particle
   resampled from the weights (:func:`~mocap.optimize.resample.select`);
3. mutated by a Gaussian with covariance ``c * Cov(set) + floor``, clamped or reflected into the
   joint limits (:mod:`~mocap.optimize.mutation`).

After the last weighting the estimate is the weighted mean of the particle set (the paper).
:func:`hierarchical_isa` runs ISA stage by stage over a body partition (torso and global DoFs
first, then each limb) with ``N = 2n + P`` particles for a stage of n DoFs.

All randomness comes from the caller's ``torch.Generator``: the same seed gives the same result,
and ``generator.get_state()`` / ``set_state()`` save and restore a run mid-sequence (checkpoints).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Literal, NamedTuple

import torch
from torch import Tensor

from mocap.body.partition import particle_count
from mocap.config import param
from mocap.errors import ConfigError, InputError
from mocap.optimize import mutation, resample, schedule

__all__ = ["ISAConfig", "ISAResult", "HierarchicalResult", "isa_optimize", "hierarchical_isa", "initial_spreads"]

EnergyFn = Callable[[Tensor], Tensor]


@dataclasses.dataclass
class ISAConfig:
    """Interacting simulated annealing (paper section 4.2; Gall et al. 2007 for what it leaves open)."""

    iterations: int = param(25, "annealing iterations per stage (one batched energy call each)", "paper")
    extra_particles: int = param(40, "P in N = 2n + P particles for a stage of n DoFs", "paper")
    schedule: Literal["adaptive", "polynomial"] = param(
        "adaptive", "'adaptive': beta_k from a target ESS/N; 'polynomial': beta0 * (k+1)^b", "chosen"
    )
    target_ess: float = param(0.3, "adaptive schedule: ESS/N the weights of every iteration keep", "chosen")
    monotone_beta: bool = param(True, "adaptive schedule: never let beta_k fall below beta_(k-1)", "chosen")
    beta0: float = param(1.0, "polynomial schedule: beta of the first iteration (1 / energy units)", "chosen")
    beta_exponent: float = param(0.7, "polynomial schedule: exponent b of (k+1)^b", "chosen")
    resampling: Literal["multinomial", "systematic"] = param(
        "systematic", "how replaced particles are drawn in the selection step", "chosen"
    )
    mutation_factor: float = param(0.6, "c: mutation covariance = c * sample covariance + floor", "chosen")
    floor_fraction: float = param(0.05, "std floor of the mutation per DoF, as a fraction of its initial spread", "chosen")
    limit_mode: Literal["clamp", "reflect"] = param("reflect", "how moves beyond a joint limit come back", "chosen")
    keep_start: bool = param(True, "particle 0 of the initial set is the start pose itself", "chosen")
    estimate: Literal["weighted_mean", "best"] = param(
        "weighted_mean", "result: weighted mean of the last set (paper) or the best particle seen", "paper"
    )
    spread_translation: float = param(0.05, "initial std of the global translation DoFs (metres)", "chosen")
    spread_global_rotation: float = param(0.1, "initial std of the global rotation DoFs (radians)", "chosen")
    spread_joint: float = param(0.15, "initial std of every joint angle (radians)", "chosen")
    stage_spread_scale: dict[str, float] = param({}, "per-stage factor on the initial spreads, stage -> factor", "chosen")

    def validate(self) -> None:
        if self.iterations < 1:
            raise ConfigError(f"isa iterations must be >= 1, got {self.iterations}")
        if self.extra_particles < 0:
            raise ConfigError(f"isa extra_particles must be >= 0, got {self.extra_particles}")
        if not 0 < self.target_ess < 1:
            raise ConfigError(f"isa target_ess must be in (0, 1), got {self.target_ess}")
        if self.mutation_factor < 0 or self.floor_fraction < 0:
            raise ConfigError("isa mutation_factor and floor_fraction must be >= 0")
        choices = {
            "schedule": ("adaptive", "polynomial"),
            "resampling": ("multinomial", "systematic"),
            "limit_mode": ("clamp", "reflect"),
            "estimate": ("weighted_mean", "best"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(f"isa {name} must be one of {allowed}, got {getattr(self, name)!r}")


class ISAResult(NamedTuple):
    """One ISA run over n DoFs with N particles and K iterations.

    estimate: (n,) the configured result (weighted mean by default);
    best: (n,) the lowest-energy particle ever evaluated, best_energy: () its energy;
    weighted_mean: (n,) weighted mean of the last set; spread: (n,) per-DoF std of the last set;
    energies: (K, N) energies of every iteration's set; betas: (K,) the schedule used;
    particles: (N, n) and weights: (N,) the last weighted set;
    generator_state: the generator's state after the run (``generator.set_state`` resumes).
    """

    estimate: Tensor
    best: Tensor
    best_energy: Tensor
    weighted_mean: Tensor
    spread: Tensor
    energies: Tensor
    betas: Tensor
    particles: Tensor
    weights: Tensor
    generator_state: Tensor


class HierarchicalResult(NamedTuple):
    """pose (39,), spread (39,) (stage DoFs: the spread of their last set; others: the input),
    stages: stage name -> its ISAResult. Unpacks as ``pose, spread, stages``."""

    pose: Tensor
    spread: Tensor
    stages: dict[str, ISAResult]


def _as_vector(x, n: int, name: str, like: Tensor) -> Tensor:
    t = torch.as_tensor(x, dtype=like.dtype, device=like.device)
    if t.dim() == 0:
        t = t.expand(n)
    if t.shape != (n,):
        raise InputError(f"isa: {name} must have shape ({n},), got {tuple(t.shape)}")
    return t.clone()


def _energies(energy_fn: EnergyFn, particles: Tensor) -> Tensor:
    with torch.no_grad():
        e = energy_fn(particles)
    e = torch.as_tensor(e).reshape(-1).to(device=particles.device, dtype=torch.float64)
    if e.shape[0] != particles.shape[0]:
        raise InputError(f"isa: energy_fn returned {e.shape[0]} energies for {particles.shape[0]} particles")
    # a NaN/inf energy (pose outside what the energy can evaluate) loses the particle
    finite = torch.isfinite(e)
    if not bool(finite.any()):
        raise InputError("isa: energy_fn returned no finite energy")
    return torch.where(finite, e, torch.full_like(e, float(e[finite].max()) * 2 + 1e30))


def isa_optimize(
    energy_fn: EnergyFn,
    mean: Tensor,
    lower: Tensor,
    upper: Tensor,
    cfg: ISAConfig,
    generator: torch.Generator,
    init_spread: Tensor,
    num_particles: int | None = None,
) -> ISAResult:
    """Minimize ``energy_fn`` over n DoFs by interacting simulated annealing.

    Args:
        energy_fn: particles (N, n) -> energies (N,); called once per iteration with all particles.
        mean: (n,) start; the initial set is ``mean + init_spread * N(0, 1)`` inside the limits.
        lower, upper: (n,) limits (+-inf for none).
        cfg: the ISA config; generator: the source of all randomness.
        init_spread: (n,) initial std per DoF (radians / metres); 0 freezes a DoF.
        num_particles: N; default ``2n + cfg.extra_particles`` (the paper's).
    Returns:
        ISAResult; ``energy_fn`` was called exactly ``cfg.iterations`` times.
    """
    cfg.validate()
    if mean.dim() != 1:
        raise InputError(f"isa: mean must be a vector (n,), got shape {tuple(mean.shape)}")
    n = mean.shape[0]
    dtype, device = mean.dtype, mean.device
    lower = _as_vector(lower, n, "lower", mean)
    upper = _as_vector(upper, n, "upper", mean)
    spread0 = _as_vector(init_spread, n, "init_spread", mean).abs()
    if bool((lower > upper).any()):
        raise InputError("isa: a lower limit is above its upper limit")
    N = int(num_particles) if num_particles is not None else particle_count(n, cfg.extra_particles)
    if N < 2:
        raise InputError(f"isa: needs at least 2 particles, got {N}")
    floor = cfg.floor_fraction * spread0

    start = mutation.apply_limits(mean.detach(), lower, upper, "clamp")
    z = torch.randn(N, n, generator=generator, dtype=torch.float64, device=device).to(dtype)
    x = mutation.apply_limits(start + z * spread0, lower, upper, cfg.limit_mode)
    if cfg.keep_start:
        x[0] = start

    energies_hist, betas = [], []
    best, best_e = x[0].clone(), torch.tensor(float("inf"), dtype=torch.float64, device=device)
    beta_prev = 0.0
    for k in range(cfg.iterations):
        e = _energies(energy_fn, x)
        energies_hist.append(e)
        i_min = int(torch.argmin(e))
        if e[i_min] < best_e:
            best_e, best = e[i_min].clone(), x[i_min].clone()
        if cfg.schedule == "adaptive":
            beta = schedule.adaptive_beta(e, cfg.target_ess, beta_prev if cfg.monotone_beta else 0.0)
        else:
            beta = schedule.polynomial_beta(k, cfg.beta0, cfg.beta_exponent)
        betas.append(beta)
        beta_prev = beta
        w = schedule.normalized_weights(e, beta)
        if k == cfg.iterations - 1:
            break
        x = x[resample.select(w, cfg.resampling, generator)]
        cov = mutation.mutation_covariance(x, cfg.mutation_factor, floor)
        x = mutation.apply_limits(x + mutation.gaussian_step(cov, N, generator, dtype), lower, upper, cfg.limit_mode)

    wd = w.to(dtype)
    wmean = (wd[:, None] * x).sum(0)
    estimate = wmean if cfg.estimate == "weighted_mean" else best
    return ISAResult(
        estimate=estimate,
        best=best,
        best_energy=best_e,
        weighted_mean=wmean,
        spread=x.std(0, unbiased=True),
        energies=torch.stack(energies_hist),
        betas=torch.tensor(betas, dtype=torch.float64),
        particles=x,
        weights=wd,
        generator_state=generator.get_state(),
    )


def initial_spreads(cfg: ISAConfig, dtype: torch.dtype = torch.float32, device=None) -> Tensor:
    """(39,) initial ISA spreads from the config: translation, global rotation, joint angles."""
    from mocap.body.skeleton import NUM_DOFS

    s = torch.full((NUM_DOFS,), cfg.spread_joint, dtype=dtype, device=device)
    s[:3] = cfg.spread_translation
    s[3:6] = cfg.spread_global_rotation
    return s


def hierarchical_isa(
    energy_full: EnergyFn,
    pose: Tensor,
    stages: dict[str, list[int]],
    cfg: ISAConfig,
    generator: torch.Generator,
    spreads: Tensor,
    lower: Tensor | None = None,
    upper: Tensor | None = None,
) -> HierarchicalResult:
    """ISA stage by stage, the others held fixed at their current estimate.

    Args:
        energy_full: full poses (N, D) -> (N,), called once per iteration of each stage.
        pose: (D,) start (D = 39 for the body); stages: name -> DoF indices, run in order
            (e.g. ``resolve_partition(DEFAULT_PARTITION)``: torso/global first, then the limbs).
        spreads: (D,) initial std per DoF, scaled per stage by ``cfg.stage_spread_scale``.
        lower, upper: (D,) limits (default none), e.g. ``model.skeleton.lower/upper``.
    Returns:
        HierarchicalResult(pose (D,), spread (D,), stages {name: ISAResult}).
    """
    if pose.dim() != 1:
        raise InputError(f"hierarchical_isa: pose must be a vector, got shape {tuple(pose.shape)}")
    D = pose.shape[0]
    inf = torch.full((D,), float("inf"), dtype=pose.dtype, device=pose.device)
    lower = -inf if lower is None else _as_vector(lower, D, "lower", pose)
    upper = inf if upper is None else _as_vector(upper, D, "upper", pose)
    spreads = _as_vector(spreads, D, "spreads", pose)
    unknown = [s for s in cfg.stage_spread_scale if s not in stages]
    if unknown:
        raise ConfigError(f"isa stage_spread_scale names unknown stage '{unknown[0]}'")
    current = pose.detach().clone()
    spread_out = spreads.clone()
    results: dict[str, ISAResult] = {}
    for name, dofs in stages.items():
        idx = torch.as_tensor(list(dofs), dtype=torch.long, device=pose.device)
        if idx.numel() == 0:
            continue
        if bool(((idx < 0) | (idx >= D)).any()):
            raise InputError(f"hierarchical_isa: stage '{name}' has a DoF index outside 0..{D - 1}")
        base = current.clone()

        def stage_energy(p: Tensor, base=base, idx=idx) -> Tensor:
            full = base.expand(p.shape[0], D).clone()
            full[:, idx] = p  # the stage's particles fill their DoFs into copies of the pose
            return energy_full(full)

        scale = cfg.stage_spread_scale.get(name, 1.0)
        res = isa_optimize(
            stage_energy, base[idx], lower[idx], upper[idx], cfg, generator, spreads[idx] * scale
        )
        current[idx] = res.estimate
        spread_out[idx] = res.spread
        results[name] = res
    return HierarchicalResult(current, spread_out, results)
