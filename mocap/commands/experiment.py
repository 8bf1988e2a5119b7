"""``mocap experiment FILE [--out OUT] [--workers N] [--ray ADDRESS|local] [--set k=v] [--dry-run]``."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "run a grid of takes x config variants from a YAML/TOML file; writes OUT/table.md, table.csv, plots"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, metavar="FILE", help="experiment file (YAML/TOML), e.g. experiments/ablations/isa.yaml")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: experiment-results/<file stem>)")
    p.add_argument("--workers", type=int, default=1, help="runs in parallel (processes, or Ray tasks with --ray)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run each run as a Ray task: 'local' starts a local instance, else a cluster address")
    p.add_argument("--tier", default=None, help="replace the file's suite tier (small, dev, full)")
    p.add_argument("--takes", default=None, help="comma-separated suite takes to use instead of the file's")
    p.add_argument("--frames", default=None, help="timeline frames A:B instead of the file's (quick checks)")
    p.add_argument("--variants", default=None, help="comma-separated variants of the file to run (default: all)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key of every variant of our tracker, e.g. sampler.isa.iterations=10")
    p.add_argument("--dry-run", action="store_true", help="check the file and list the grid; run nothing")
    p.add_argument("--report-only", action="store_true",
                   help="write the tables and plots from the finished runs in OUT (also those of another "
                   "code version with the same settings); run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args) -> int:
    import sys

    from mocap.errors import InputError
    from mocap.experiment.runner import run_experiment
    from mocap.experiment.schema import load_experiment, resolve_variants
    from mocap.experiment.takes import resolve_takes

    if args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    spec, here = load_experiment(args.file, tier=args.tier)
    if args.takes is not None:
        spec.takes.names = [t for t in args.takes.split(",") if t]
    if args.variants is not None:
        names = [v for v in args.variants.split(",") if v]
        unknown = [v for v in names if v not in spec.variants]
        if unknown or not names:
            raise InputError(f"--variants: no variant '{unknown[0] if unknown else ''}' in {args.file} "
                             f"(it has {', '.join(spec.variants)})")
        spec.variants = {k: v for k, v in spec.variants.items() if k in names}
    if args.frames is not None:
        from mocap.experiment.schema import frame_range

        frame_range(args.frames)  # one-line error on a bad range
        spec.track.frames = args.frames
    if args.dry_run:
        variants = resolve_variants(spec, here, args.set)
        takes = resolve_takes(spec.takes, here)
        from mocap.experiment.schema import describe_spec

        h = describe_spec(spec)
        print(f"{spec.name}: {len(takes)} takes x {len(variants)} variants = {len(takes) * len(variants)} runs")
        print(f"  frames {h['frames']}, {h['track']}, tier {h['tier']}, base {h['base']}")
        for t in takes:
            state = "" if t.synth is None or (t.path / "synth.json").is_file() else " (to generate)"
            print(f"  take {t.name}: {t.path}{state}")
        for v in variants:
            print(f"  variant {v.label}: {v.settings}")
        return 0
    out = args.out or Path("experiment-results") / args.file.stem
    if args.report_only:
        from mocap.experiment.runner import report_only

        res = report_only(spec, here, out, extra_set=args.set)
        print(f"{spec.name}: {len(res.records)} of {len(res.jobs)} runs finished -> {out / 'table.md'}")
        return 0
    res = run_experiment(spec, here, out, workers=args.workers, ray_address=args.ray, extra_set=args.set,
                         progress=not args.no_progress)
    print(f"{len(res.jobs)} runs: {len(res.ran)} ran, {len(res.cached)} cached, {len(res.failed)} failed -> {out / 'table.md'}")
    print((out / "table.md").read_text(encoding="utf-8"))
    for r in res.failed:
        print(f"failed: {r['take']}/{r['variant']}: {r.get('error')}", file=sys.stderr)
    return 1 if res.failed else 0
