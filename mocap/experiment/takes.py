"""The takes of an experiment: folders as they are, suite takes generated once into a cache.

A generated take lives in ``CACHE/<name>-<hash of its SynthConfig>/``; it is written to a
``.partial`` folder and renamed when complete, so an interrupted generation is redone, never
used half made. Every take is identified by a fingerprint of the files tracking and scoring read
(cameras.json, sync.json, init.json, the videos, gt/init.json, gt/motion.npz, gt/markers.npz), so
a cached run is reused only on the very same take.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from mocap.errors import ConfigError, InputError
from mocap.experiment.schema import TakesSpec, find_path

FINGERPRINT_FILES = ("cameras.json", "sync.json", "init.json", "gt/init.json", "gt/motion.npz", "gt/markers.npz")


@dataclass
class TakeRef:
    """A take the grid runs on."""

    name: str
    path: Path
    source: str  # "folder" or "suite:<file>:<tier>"
    synth: object | None = None  # the SynthConfig of a suite take not made yet


def default_cache() -> Path:
    root = os.environ.get("MOCAP_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "mocap"))
    return Path(root) / "experiment-takes"


def synth_key(cfg) -> str:
    """12 hex digits of a SynthConfig (the motion file by content, not by path)."""
    from mocap.synth.take import motion_path

    d = dataclasses.asdict(cfg)
    d["motion"] = hashlib.sha256(motion_path(cfg.motion).read_bytes()).hexdigest()
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:12]


def resolve_takes(spec: TakesSpec, here: Path | None) -> list[TakeRef]:
    """The takes of a spec, in order (folders first); suite takes are not generated here."""
    refs: list[TakeRef] = []
    for text in spec.folders:
        p = find_path(text, here, "take folder")
        if not p.is_dir():
            raise ConfigError(f"take folder is not a folder: {text}")
        refs.append(TakeRef(p.name, p, "folder"))
    if spec.suite:
        from mocap.synth.suite import load_suite, tier_configs

        suite_path = find_path(spec.suite, here, "suite file")
        suite = load_suite(suite_path)
        cfgs = tier_configs(suite, spec.tier, list(spec.names) or None)
        cache = Path(spec.cache).expanduser() if spec.cache else default_cache()
        if spec.cache and not cache.is_absolute() and here is not None:
            cache = here / cache
        for cfg in cfgs:
            try:
                key = synth_key(cfg)
            except InputError as e:
                raise ConfigError(f"suite take '{cfg.name}': {e}") from None
            refs.append(TakeRef(cfg.name, cache / f"{cfg.name}-{key}", f"suite:{suite_path.name}:{spec.tier}", cfg))
    names = [r.name for r in refs]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise ConfigError(f"two takes are named '{dup}' (take names must be unique)")
    return refs


def ensure_take(ref: TakeRef, progress: bool = False) -> Path:
    """Generate a suite take if its folder is missing (atomically); returns its folder."""
    if ref.synth is None or (ref.path / "synth.json").is_file():
        return ref.path
    from mocap.synth.take import synthesize

    partial = ref.path.with_name(ref.path.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)
    partial.parent.mkdir(parents=True, exist_ok=True)
    synthesize(ref.synth, partial, progress=progress)
    if ref.path.exists():  # another process made it meanwhile
        shutil.rmtree(partial)
    else:
        os.replace(partial, ref.path)
    return ref.path


def fingerprint(path: Path) -> str:
    """16 hex digits of the files of a take that tracking and scoring read."""
    h = hashlib.sha256()
    files = [path / f for f in FINGERPRINT_FILES]
    vdir = path / "videos"
    files += sorted(vdir.iterdir()) if vdir.is_dir() else []
    for f in files:
        if not f.is_file():
            continue
        h.update(str(f.relative_to(path)).encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()[:16]


def camera_names(path: Path, cameras) -> list[str] | None:
    """The camera list of a run: names as given, or the first N of the take's videos."""
    if cameras is None:
        return None
    if isinstance(cameras, int):
        from mocap.take import VIDEO_SUFFIXES

        vdir = path / "videos"
        names = [p.stem for p in sorted(vdir.glob("*")) if p.suffix.lower() in VIDEO_SUFFIXES] if vdir.is_dir() else []
        if cameras > len(names):
            raise InputError(f"{path.name}: {cameras} cameras asked, the take has {len(names)}")
        return names[:cameras]
    return list(cameras)
