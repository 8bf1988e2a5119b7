"""Tracking methods an experiment can compare: name -> (config dataclass, run function).

A run function has the signature of :func:`mocap.track.run.track`: ``fn(req: TrackRequest, cfg)
-> dict`` (a summary with at least ``frames`` and ``seconds_per_frame``); it writes the contract's
result folder at ``req.out``. ``"ours"`` is the project's tracker; the baselines of
``mocap.baselines`` (``METHODS = {"posecut": (PoseCutConfig, fn), "hasler": (HaslerConfig, fn)}``)
are merged in when that package imports, so a variant may say ``method: posecut``.
"""

from __future__ import annotations

import hashlib
import importlib.util
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mocap.errors import ConfigError

#: Packages whose source decides what "ours" computes (hashed into the run cache keys).
TRACKER_SOURCES: tuple[str, ...] = (
    "mocap.body", "mocap.cameras", "mocap.appearance", "mocap.energy", "mocap.optimize",
    "mocap.track", "mocap.results", "mocap.take", "mocap.config", "mocap.motion", "renderers",
)


@dataclass(frozen=True)
class Method:
    """One registered method."""

    name: str
    config_cls: type
    run: Callable[[Any, Any], dict]
    sources: tuple[str, ...] = TRACKER_SOURCES  # modules/packages whose code is hashed

    def __iter__(self):  # unpacks as the (config dataclass, run function) pair
        return iter((self.config_cls, self.run))


def _ours() -> Method:
    from mocap.track.config import TrackConfig
    from mocap.track.run import track

    return Method("ours", TrackConfig, track)


_EXTRA: dict[str, Method] = {}


def register_method(name: str, config_cls: type, run: Callable, sources: tuple[str, ...] = ()) -> None:
    """Add a method (e.g. from a plug-in or a test); ``sources`` adds modules to its code hash."""
    _EXTRA[name] = Method(name, config_cls, run, TRACKER_SOURCES + tuple(sources))


#: why ``mocap.baselines`` did not import (None: it did, or it is absent)
BASELINES_ERROR: list[str] = []


def _baselines() -> dict[str, Method]:
    """The baselines' methods; a baseline that fails to import only hides the baselines."""
    BASELINES_ERROR.clear()
    try:
        import mocap.baselines as b
    except ModuleNotFoundError as e:
        if e.name != "mocap.baselines":
            BASELINES_ERROR.append(f"mocap.baselines failed to import: {e}")
        return {}
    except Exception as e:  # a broken baseline must not stop experiments of the tracker
        BASELINES_ERROR.append(f"mocap.baselines failed to import: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
        return {}
    found = getattr(b, "METHODS", {}) or {}
    return {name: Method(name, cls, fn, TRACKER_SOURCES + ("mocap.baselines",)) for name, (cls, fn) in found.items()}


def available_methods() -> dict[str, Method]:
    """Every method: ours, the baselines (if ``mocap.baselines`` imports) and registered ones."""
    out = {"ours": _ours()}
    out.update(_baselines())
    out.update(_EXTRA)
    return out


def get_method(name: str) -> Method:
    methods = available_methods()
    if name not in methods:
        why = f"; {BASELINES_ERROR[0]}" if BASELINES_ERROR else ""
        raise ConfigError(f"unknown method '{name}' (methods: {', '.join(methods)}){why}")
    return methods[name]


# ----------------------------------------------------------------------------- code version

_CODE_HASHES: dict[tuple[str, ...], str] = {}


def _source_files(module: str) -> list[tuple[str, Path]]:
    """(path relative to the package, file) of every .py file of a module or package."""
    spec = importlib.util.find_spec(module)
    if spec is None:
        return []
    if spec.submodule_search_locations:  # a package: every .py below it
        files: list[tuple[str, Path]] = []
        for loc in spec.submodule_search_locations:
            files += sorted((str(f.relative_to(loc)), f) for f in Path(loc).rglob("*.py"))
        return files
    if spec.origin and spec.origin.endswith(".py"):
        return [(Path(spec.origin).name, Path(spec.origin))]
    return []


def code_version(method: Method, mode: str = "source") -> str:
    """16 hex digits naming the code a method runs.

    ``"source"``: a hash of the source files of its packages (any edit there re-runs the grid);
    ``"package"``: only ``mocap.__version__`` (keeps cached runs across code edits). Computed once
    per process, so a run of the grid sees one version even while files change underneath.
    """
    import mocap

    if mode == "package":
        return hashlib.sha256(f"mocap {mocap.__version__}".encode()).hexdigest()[:16]
    key = method.sources
    if key not in _CODE_HASHES:
        h = hashlib.sha256(f"mocap {mocap.__version__}".encode())
        for module in key:
            for rel, f in _source_files(module):
                if "__pycache__" in f.parts:
                    continue
                h.update(f"{module}:{rel}:".encode())
                h.update(f.read_bytes())
        _CODE_HASHES[key] = h.hexdigest()[:16]
    return _CODE_HASHES[key]
