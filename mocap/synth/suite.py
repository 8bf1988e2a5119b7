"""Benchmark suites: a YAML list of seeded takes and tiers that select and shrink them.

::

    motion_dir: ../../../shared/data/motions   # relative to the suite file ($MOCAP_MOTIONS wins)
    defaults: {fps: 60, width: 960, height: 540, cameras: 2, ...}   # SynthConfig fields
    takes:
      walk: {motion: 02_02_walk.bvh, seed: 401, frames: 300}
      ...
    tiers:
      small: {takes: [builtin_walk, shadows], width: 480, height: 270, max_frames: 30}
      full: {takes: all}

A tier's other keys override every selected take (``max_frames`` caps ``frames``). Generating a
tier writes ``OUT/<take>/`` per take and ``OUT/suite.json`` (what was made, with timings).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import yaml

from mocap.errors import ConfigError
from mocap.synth.take import SynthConfig, synthesize

_FIELDS = {f.name for f in dataclasses.fields(SynthConfig)} - {"name"}
_TIER_KEYS = _FIELDS | {"takes", "max_frames", "note"}


def load_suite(path: str | os.PathLike) -> dict:
    """Read and check a suite file (ConfigError naming the file and key on any problem)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: suite file not found") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict) or not isinstance(data.get("takes"), dict) or not data["takes"]:
        raise ConfigError(f"{path}: a suite needs a 'takes' mapping of name: settings")
    for key in data:
        if key not in ("motion_dir", "defaults", "takes", "tiers", "note"):
            raise ConfigError(f"{path}: unknown top-level key '{key}'")
    for where, block in [("defaults", data.get("defaults") or {})] + [
            (f"takes.{n}", t) for n, t in data["takes"].items()]:
        if not isinstance(block, dict):
            raise ConfigError(f"{path}: '{where}' must be a mapping")
        bad = [k for k in block if k not in _FIELDS]
        if bad:
            raise ConfigError(f"{path}: unknown key '{bad[0]}' in {where} (known: {', '.join(sorted(_FIELDS))})")
    for name, tier in (data.get("tiers") or {}).items():
        bad = [k for k in tier if k not in _TIER_KEYS]
        if bad:
            raise ConfigError(f"{path}: unknown key '{bad[0]}' in tiers.{name}")
        sel = tier.get("takes", "all")
        if sel != "all":
            missing = [t for t in sel if t not in data["takes"]]
            if missing:
                raise ConfigError(f"{path}: tier '{name}' lists unknown take '{missing[0]}'")
    env = os.environ.get("MOCAP_MOTIONS")
    motion_dir = Path(env) if env else (path.parent / str(data.get("motion_dir", "."))).resolve()
    return {"path": path, "motion_dir": motion_dir, "defaults": data.get("defaults") or {},
            "takes": data["takes"], "tiers": data.get("tiers") or {}}


def tier_configs(suite: dict, tier: str, only: list[str] | None = None) -> list[SynthConfig]:
    """The configs of a tier's takes, in file order."""
    tiers = suite["tiers"]
    if tier not in tiers:
        raise ConfigError(f"{suite['path']}: no tier '{tier}' (tiers: {', '.join(tiers) or 'none'})")
    t = dict(tiers[tier])
    names = list(suite["takes"]) if t.get("takes", "all") == "all" else list(t["takes"])
    if only:
        unknown = [n for n in only if n not in names]
        if unknown:
            raise ConfigError(f"take '{unknown[0]}' is not in tier '{tier}' (takes: {', '.join(names)})")
        names = [n for n in names if n in only]
    cap = t.pop("max_frames", None)
    t.pop("takes", None)
    t.pop("note", None)
    out = []
    for n in names:
        kw = {**suite["defaults"], **suite["takes"][n], **t}
        motion = str(kw.get("motion", "builtin"))
        if motion not in ("builtin", "default") and not os.path.isabs(motion):
            kw["motion"] = str(suite["motion_dir"] / motion)
        if cap is not None:
            kw["frames"] = min(int(kw.get("frames", SynthConfig.frames)), int(cap))
        try:
            out.append(SynthConfig(name=n, **kw).check())
        except TypeError as e:
            raise ConfigError(f"{suite['path']}: take '{n}': {e}") from None
    return out


def run_suite(path: str | os.PathLike, tier: str, out: str | os.PathLike, only: list[str] | None = None,
              progress: bool = True, force: bool = False, log=print) -> list[dict]:
    """Generate every take of a tier under ``out``; returns their summaries."""
    suite = load_suite(path)
    cfgs = tier_configs(suite, tier, only)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done = []
    t0 = time.perf_counter()
    for k, cfg in enumerate(cfgs):
        log(f"[{k + 1}/{len(cfgs)}] {cfg.name}: {Path(cfg.motion).name}, {cfg.cameras} cameras, "
            f"{cfg.frames} frames at {cfg.width}x{cfg.height}")
        s = synthesize(cfg, out / cfg.name, progress=progress, force=force)
        done.append({"take": cfg.name, "seconds": round(s["timing"]["total_s"], 1),
                     "fit_residual_cm": round(s["truth"]["fit_residual_cm_mean"], 3),
                     "frames": cfg.frames, "cameras": cfg.cameras, "size": [cfg.width, cfg.height]})
        log(f"    {s['timing']['total_s']:.0f} s, fit residual {s['truth']['fit_residual_cm_mean']:.2f} cm")
    index = {"suite": str(Path(path)), "tier": tier, "takes": done,
             "minutes": round((time.perf_counter() - t0) / 60, 2)}
    (out / "suite.json").write_text(json.dumps(index, indent=2) + "\n", encoding="utf-8")
    return done
