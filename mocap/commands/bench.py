"""``mocap bench``: the performance benchmarks, printed and written to benchmarks/results/."""

from __future__ import annotations

import importlib
import json
import platform
from pathlib import Path

from tqdm import tqdm

from mocap.errors import InputError

HELP = "performance benchmarks (figures printed and written to benchmarks/results/*.json)"

#: benchmark name -> module with ``run(quick=False, device=...) -> dict``.
BENCHMARKS: dict[str, str] = {
    "body": "mocap.body.benchmark",
    "render": "renderers.benchmark",
    "energy": "mocap.energy.benchmark",
    "track": "mocap.track.benchmark",
    "calibrate": "mocap.calibrate.benchmark",
}


def add_arguments(p) -> None:
    p.add_argument("names", nargs="*", help=f"benchmarks to run (default all: {', '.join(BENCHMARKS)})")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--out", default="benchmarks/results", help="folder for the JSON results")


def _available(name: str):
    try:
        return importlib.import_module(BENCHMARKS[name])
    except ModuleNotFoundError:
        return None


def run(args) -> int:
    names = args.names or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        raise InputError(f"unknown benchmark '{unknown[0]}' (known: {', '.join(BENCHMARKS)})")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in tqdm(names, desc="bench", unit="benchmark"):
        mod = _available(name)
        if mod is None:
            tqdm.write(f"{name}: not available in this version, skipped")
            continue
        kwargs = {"quick": args.quick}
        if "device" in mod.run.__code__.co_varnames:
            kwargs["device"] = args.device
        result = mod.run(**kwargs)
        result.setdefault("machine", f"{platform.node()} {platform.processor() or platform.machine()}")
        (out / f"{name}.json").write_text(json.dumps(result, indent=2))
        tqdm.write(f"{name}: " + ", ".join(f"{k}={_fmt(v)}" for k, v in result.items() if not isinstance(v, (dict, list))))
    return 0


def _fmt(v):
    return f"{v:.3g}" if isinstance(v, float) else str(v)
