"""The ``mocap`` command line: one verb per pipeline stage (see the project contract).

Each verb lives in its own module exposing ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``; modules are imported only when their verb runs, so ``mocap --help``
stays fast. A :class:`~mocap.errors.MocapError` anywhere becomes one line on stderr and exit
code 2; Ctrl-C exits 130 (long verbs checkpoint, so ``--resume`` continues).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from mocap.errors import MocapError

#: verb -> (module, one-line help). Order is the pipeline's.
VERBS: dict[str, tuple[str, str]] = {
    "demo": ("mocap.commands.demo", "the main job on the embedded default take"),
    "synth": ("mocap.synth.command", "render a synthetic handheld take from a BVH motion"),
    "sync": ("mocap.commands.sync", "find per-camera frame offsets from the flash"),
    "calibrate": ("mocap.commands.calibrate", "moving-camera calibration (SfM) or --import"),
    "init": ("mocap.commands.init", "pose at the key frames and the actor shape"),
    "track": ("mocap.track.command", "track a take"),
    "run": ("mocap.commands.run", "everything from raw videos"),
    "eval": ("mocap.evaluate.command", "score a result against ground truth"),
    "experiment": ("mocap.commands.experiment", "run a grid of configs x takes"),
    "bench": ("mocap.commands.bench", "performance benchmarks"),
}


def _load(verb: str):
    module, _ = VERBS[verb]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name and (e.name == module or module.startswith(e.name + ".")):
            return None  # the verb's issue has not landed yet
        raise


def build_parser(verb: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mocap",
        description="Markerless motion capture from sparse handheld video cameras.",
    )
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    for name, (_, help_text) in VERBS.items():
        mod = _load(name) if name == verb else None
        p = sub.add_parser(name, help=getattr(mod, "HELP", help_text), description=help_text)
        if mod is not None:
            mod.add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    verb = next((a for a in argv if not a.startswith("-")), None)
    if verb is not None and verb not in VERBS:
        print(f"mocap: unknown verb '{verb}' (verbs: {', '.join(VERBS)})", file=sys.stderr)
        return 2
    parser = build_parser(verb)
    args = parser.parse_args(argv)
    if args.verb is None:
        parser.print_help()
        return 0
    mod = _load(args.verb)
    if mod is None:
        print(f"mocap {args.verb}: not available yet in this version", file=sys.stderr)
        return 3
    try:
        return int(mod.run(args) or 0)
    except MocapError as e:
        print(f"mocap {args.verb}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mocap {args.verb}: interrupted (finished work is kept; use --resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
