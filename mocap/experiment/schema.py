"""The experiment file (YAML/TOML): takes x variants, checked strictly like every config.

::

    name: fig12_isa
    note: what it reproduces
    takes:                                   # folders, and/or a benchmark suite's tier
      suite: experiments/benchmarks/handheld.yaml
      tier: dev
      names: [walk, karate]                  # empty: every take of the tier
    base: experiments/configs/default.yaml   # config of every variant of our tracker
    set: {sampler.isa.iterations: 25}        # overrides shared by those variants
    track: {frames: [0, 100], init: gt, shape: true, cameras: null}
    variants:
      isa_refine: {}
      refine_only: {set: {sampler.enabled: false}}
      posecut: {method: posecut}
    metrics: {lost_cm: 10}

Paths are looked up relative to the file, then the working folder, then the project root. An
unknown key or a wrong type anywhere is a one-line :class:`~mocap.errors.ConfigError` naming it.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from mocap.config import apply_overrides, from_dict, merge, param, read_config_file, to_dict
from mocap.errors import ConfigError

PROJECT_ROOT = Path(__file__).resolve().parents[2]


@dataclass
class TakesSpec:
    """Which takes: folders, and/or the takes of a benchmark suite tier (made on demand)."""

    folders: list[str] = param([], "take folders (relative to the experiment file)")
    suite: str | None = param(None, "a benchmark suite file, e.g. experiments/benchmarks/handheld.yaml")
    tier: str = param("dev", "the suite's tier (small, dev, full)")
    names: list[str] = param([], "takes of the tier to use (empty: all of them)")
    cache: str | None = param(None, "folder of generated suite takes (default: $MOCAP_CACHE_DIR/experiment-takes)")


@dataclass
class TrackOptions:
    """How each run is tracked (the ``mocap track`` options)."""

    frames: list[int] | str | None = param(None, "timeline frames [A, B] (B exclusive) or 'A:B'; null: all")
    init: Literal["auto", "gt"] = param("gt", "key frame poses: init.json (auto) or the ground truth (gt)")
    shape: bool | Literal["true", "init", "default"] = param(
        True, "actor shape: true / init: the init's (the true one on synthetic takes with init gt); "
        "default / false: the template"
    )
    cameras: list[str] | int | None = param(None, "camera names, or N for the take's first N cameras; null: all")
    overlays: bool = param(False, "write the overlay videos of every run")

    def check(self) -> None:
        frame_range(self.frames)
        if isinstance(self.cameras, int) and not 1 <= self.cameras <= 8:
            raise ConfigError(f"track.cameras must be at least 1, got {self.cameras}")


@dataclass
class VariantSpec:
    """One column of the grid: a method and overrides of its config."""

    method: str = param("ours", "registered method (ours, posecut, hasler, ...)")
    base: str | None = param(None, "config file of this variant (default: the experiment's base for ours)")
    set: dict[str, Any] = param({}, "config overrides, dotted keys: {sampler.enabled: false}")
    track: dict[str, Any] = param({}, "track options of this variant over the experiment's (e.g. cameras: 1)")
    label: str = param("", "name in tables and plots (default: the variant's key)")


@dataclass
class MetricsSpec:
    """What the tables report."""

    lost_cm: float = param(10.0, "a frame with a larger marker error counts as lost")
    mpjpe: bool = param(True, "add the COCO-17 MPJPE column")
    plot_takes: list[str] = param([], "takes whose per-frame error curves are plotted (empty: all)")


@dataclass
class ExperimentSpec:
    """A whole experiment file."""

    name: str = param("", "name of the experiment (default: the file's stem)")
    note: str = param("", "what it reproduces (stated in the table header)")
    takes: TakesSpec = param(TakesSpec(), "the takes")
    base: str | None = param("experiments/configs/default.yaml", "config of our tracker's variants")
    set: dict[str, Any] = param({}, "overrides shared by every variant whose config is a TrackConfig")
    track: TrackOptions = param(TrackOptions(), "track options of every run")
    variants: dict[str, VariantSpec] = param({}, "name -> variant")
    metrics: MetricsSpec = param(MetricsSpec(), "reported metrics")
    code_version: Literal["source", "package"] = param(
        "source", "what code identity keys the cache: a hash of the sources, or the package version"
    )

    def check(self) -> None:
        if not self.variants:
            raise ConfigError("an experiment needs at least one entry under 'variants'")
        if not self.takes.folders and not self.takes.suite:
            raise ConfigError("an experiment needs takes: 'takes.folders' or 'takes.suite'")
        if self.metrics.lost_cm <= 0:
            raise ConfigError(f"metrics.lost_cm must be positive, got {self.metrics.lost_cm}")


# ----------------------------------------------------------------------------- helpers


def frame_range(frames: list[int] | str | None) -> tuple[int, int | None]:
    """``[A, B]``, ``"A:B"`` or None -> (A, B or None)."""
    if frames is None or frames == "":
        return 0, None
    if isinstance(frames, str):
        from mocap.errors import InputError
        from mocap.track.run import parse_frames

        try:
            return parse_frames(frames)
        except InputError:
            raise ConfigError(f"track.frames must look like 'A:B' or [A, B], got {frames!r}") from None
    if len(frames) != 2:
        raise ConfigError(f"track.frames must be [A, B], got {frames!r}")
    a, b = int(frames[0]), int(frames[1])
    if not 0 <= a < b:
        raise ConfigError(f"track.frames [{a}, {b}] is empty")
    return a, b


def find_path(text: str, relative_to: Path | None, what: str, must_exist: bool = True) -> Path:
    """A path from an experiment file: absolute, or next to the file, the working folder, the project."""
    p = Path(text).expanduser()
    if p.is_absolute():
        candidates = [p]
    else:
        candidates = ([relative_to / p] if relative_to else []) + [Path.cwd() / p, PROJECT_ROOT / p]
    for c in candidates:
        if c.exists():
            return c.resolve()
    if must_exist:
        raise ConfigError(f"{what} not found: {text}")
    return candidates[0]


def nested(dotted: dict[str, Any], where: str) -> dict[str, Any]:
    """``{"a.b": 1, "c": {"d": 2}}`` -> ``{"a": {"b": 1}, "c": {"d": 2}}``."""
    out: dict[str, Any] = {}
    for key, value in dotted.items():
        if not isinstance(key, str) or not key or any(not k for k in key.split(".")):
            raise ConfigError(f"{where}: bad config key {key!r}")
        node = out
        parts = key.split(".")
        for k in parts[:-1]:
            child = node.setdefault(k, {})
            if not isinstance(child, dict):
                raise ConfigError(f"{where}: '{k}' in '{key}' is set both as a value and a section")
            node = child
        last = parts[-1]
        if isinstance(value, dict) and isinstance(node.get(last), dict):
            node[last] = merge(node[last], nested(value, where))
        else:
            node[last] = copy.deepcopy(value)
    return out


def load_experiment(path: str | Path, tier: str | None = None) -> tuple[ExperimentSpec, Path]:
    """Read and check an experiment file; ``tier`` replaces the file's suite tier."""
    path = Path(path)
    data = read_config_file(path)
    if tier is not None:
        data = merge(data, {"takes": {"tier": tier}})
    try:
        spec = from_dict(ExperimentSpec, data)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    if not spec.name:
        spec.name = path.stem
    return spec, path.resolve().parent


# ----------------------------------------------------------------------------- expansion


@dataclass
class Variant:
    """A variant with its config resolved."""

    name: str
    label: str
    method: str
    config: Any  # the method's config dataclass
    track: TrackOptions
    settings: str  # one line: what this variant changes

    def config_dict(self) -> dict:
        return to_dict(self.config)


def _describe(spec: VariantSpec, track: dict[str, Any]) -> str:
    parts = [] if spec.method == "ours" else [f"method={spec.method}"]
    if spec.base:
        parts.append(f"base={spec.base}")
    parts += [f"{k}={_short(v)}" for k, v in spec.set.items()]
    parts += [f"track.{k}={_short(v)}" for k, v in track.items()]
    return ", ".join(parts) or "(base)"


def _short(value: Any) -> str:
    if value is None:  # as the config files spell it
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_short(v) for v in value) + "]"
    return str(value)


def resolve_variants(spec: ExperimentSpec, here: Path | None, extra_set: list[str] = ()) -> list[Variant]:
    """Every variant's resolved config and track options (ConfigError naming variant and key).

    ``extra_set``: ``key=value`` overrides (the command line's ``--set``) over every variant of
    a TrackConfig-based method, after the file's.
    """
    from mocap.experiment.methods import get_method
    from mocap.track.config import TrackConfig

    out = []
    track_base = to_dict(spec.track)
    base_cache: dict[Path, dict] = {}

    def read_base(text: str, where: str) -> dict:
        p = find_path(text, here, f"{where}: base config")
        if p not in base_cache:
            base_cache[p] = read_config_file(p)
        return copy.deepcopy(base_cache[p])

    for name, v in spec.variants.items():
        where = f"variant '{name}'"
        try:
            method = get_method(v.method)
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
        cls = method.config_cls
        ours_like = isinstance(cls, type) and issubclass(cls, TrackConfig)
        data: dict = {}
        if v.base:
            data = read_base(v.base, where)
        elif ours_like and spec.base:
            data = read_base(spec.base, "experiment")
        if ours_like:
            data = merge(data, nested(spec.set, "set"))
        data = merge(data, nested(v.set, f"{where} set"))
        try:
            if ours_like and extra_set:
                data = apply_overrides(data, extra_set)
            config = from_dict(cls, data)
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
        try:
            topts = from_dict(TrackOptions, merge(track_base, v.track), prefix="track.")
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
        label = v.label or name
        if label in {x.label for x in out}:
            raise ConfigError(f"{where}: label '{label}' is used by another variant (labels must be unique)")
        out.append(Variant(name, label, v.method, config, topts, _describe(v, v.track)))
    return out


def describe_spec(spec: ExperimentSpec) -> dict[str, str]:
    """Header lines of the tables: takes, tier, track options, base, shared overrides."""
    t = spec.takes
    takes = []
    if t.suite:
        takes.append(f"suite {t.suite}, tier {t.tier}" + (f", takes {', '.join(t.names)}" if t.names else ""))
    if t.folders:
        takes.append("folders " + ", ".join(t.folders))
    a, b = frame_range(spec.track.frames)
    tr = spec.track
    return {
        "takes": "; ".join(takes),
        "tier": t.tier if t.suite else "-",
        "frames": f"{a}:{'' if b is None else b}",
        "track": f"init {tr.init}, shape {_short(tr.shape)}, cameras {tr.cameras if tr.cameras is not None else 'all'}",
        "base": spec.base or "(defaults)",
        "set": ", ".join(f"{k}={_short(v)}" for k, v in spec.set.items()) or "-",
    }


__all__ = [
    "ExperimentSpec", "MetricsSpec", "TakesSpec", "TrackOptions", "Variant", "VariantSpec",
    "describe_spec", "find_path", "frame_range", "load_experiment", "nested", "resolve_variants",
]
