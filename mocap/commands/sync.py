"""``mocap sync TAKE``: per-camera frame offsets from the flash -> ``TAKE/sync.json``."""

from __future__ import annotations

import json
from pathlib import Path

HELP = "find per-camera frame offsets from the flash and write TAKE/sync.json"


def add_arguments(p) -> None:
    p.add_argument("take", type=Path, help="take folder (videos/NAME.mp4 ...)")
    p.add_argument("--offsets", default=None, metavar="NAME=FRAMES,...",
                   help="give the offsets by hand (every camera, integers >= 0) instead of finding the flash")
    p.add_argument("--lead", type=int, default=None,
                   help="timeline frame 0 is this many frames after the flash onset "
                        "(default 8, as mocap synth; more when the flash lasts longer)")
    p.add_argument("--search", type=float, default=30.0, metavar="SECONDS",
                   help="look for the flash in the first SECONDS of every video (default 30; 0: all)")
    p.add_argument("--min-snr", type=float, default=8.0,
                   help="a flash rises at least this many noise sigmas (default 8)")
    p.add_argument("--min-rise", type=float, default=4.0,
                   help="a flash rises at least this many grey levels of 255 (default 4)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    from mocap.sync import SyncResult, flash_offsets, parse_offsets, take_videos, write_sync

    videos = take_videos(args.take)
    if args.offsets is not None:
        result = SyncResult(parse_offsets(args.offsets, list(videos)), "manual")
    else:
        result = flash_offsets(videos, lead=args.lead, search_seconds=args.search or None,
                               min_snr=args.min_snr, min_rise=args.min_rise, progress=not args.quiet)
        for n, f in result.flashes.items():
            print(f"{n}: flash at video frame {f.frame} ({f.frames} frames, +{f.rise:.0f} grey levels, "
                  f"{f.snr:.0f} sigma, next pulse {f.runner_up:.1f} sigma) -> offset {result.offsets[n]}")
    old = args.take / "sync.json"
    if old.is_file():
        try:
            before = json.loads(old.read_text()).get("offsets")
        except (json.JSONDecodeError, AttributeError):
            before = None
        if before is not None and before != result.offsets:
            print(f"replacing the offsets {before} of {old}")
    path = write_sync(args.take, result)
    how = f"flash, confidence {result.confidence:.2f}" if result.method == "flash" else "given by hand"
    print(f"offsets {result.offsets} ({how}) -> {path}")
    return 0
