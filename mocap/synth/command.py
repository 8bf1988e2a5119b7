"""``mocap synth``: render a synthetic handheld take (or a benchmark tier) with ground truth."""

from __future__ import annotations

import argparse

from mocap.errors import InputError

HELP = "render a synthetic handheld take from a BVH motion (or a benchmark suite tier)"

#: --like presets: the size and length limits of the suite's tiers.
LIKE = {"small": {"width": 480, "height": 270, "max_frames": 30},
        "dev": {"width": 480, "height": 270, "max_frames": 100},
        "full": {"width": 960, "height": 540, "max_frames": None}}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--motion", default="builtin",
                   help="BVH file on the CMU MotionBuilder skeleton ('builtin': the packaged walk)")
    p.add_argument("--cameras", type=int, default=2, help="handheld cameras, 1 to 3 (default 2)")
    p.add_argument("--frames", type=int, default=150, help="timeline frames of the take (default 150)")
    p.add_argument("--seed", type=int, default=0, help="seed of everything random (default 0)")
    p.add_argument("--out", required=True, help="the take folder to write (or the tier folder with --suite)")
    p.add_argument("--width", type=int, default=None, help="video width (default 960)")
    p.add_argument("--height", type=int, default=None, help="video height (default 540)")
    p.add_argument("--fps", type=float, default=60.0, help="video frame rate (default 60)")
    p.add_argument("--separation", type=float, default=15.0,
                   help="degrees between neighbouring cameras around the actor, 5 to 30 (default 15)")
    p.add_argument("--distance", type=float, default=3.5, help="camera distance to the actor, 2 to 6 m (default 3.5)")
    p.add_argument("--light", choices=("steady", "changing"), default="steady", help="illumination over time")
    p.add_argument("--shadows", action="store_true", help="strong moving canopy shadows")
    p.add_argument("--blur", type=int, default=0, help="motion blur: sub-frames per frame (0: off)")
    p.add_argument("--shutter", type=float, default=0.5, help="exposure time as a fraction of a frame (blur)")
    p.add_argument("--crf", type=int, default=23, help="H.264 constant rate factor (default 23)")
    p.add_argument("--preset", default="medium", help="x264 preset (default medium)")
    p.add_argument("--extend", choices=("loop", "mirror", "refuse"), default="loop",
                   help="what to do with a clip shorter than the take (default loop)")
    p.add_argument("--start", type=float, default=0.0, help="seconds into the clip where the take starts")
    p.add_argument("--supersample", type=int, default=1, help="render at 1, 2 or 3 times the size (anti-aliasing)")
    p.add_argument("--noise", type=float, default=1.0, help="sensor noise scale (0: none)")
    p.add_argument("--bvh-scale", type=float, default=None, help="metres per BVH unit (default: guessed)")
    p.add_argument("--max-offset", type=int, default=30, help="largest extra start offset of a video, frames")
    p.add_argument("--like", choices=tuple(LIKE), default=None,
                   help="size and length of a suite tier (small: 480x270, <= 30 frames; dev: <= 100)")
    p.add_argument("--suite", default=None, help="a benchmark suite file: generate a whole tier")
    p.add_argument("--tier", default=None, help="the tier of --suite to generate (small, dev, full)")
    p.add_argument("--takes", default=None, help="with --suite: only these takes (comma separated)")
    p.add_argument("--force", action="store_true", help="overwrite an existing take")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from mocap.synth.take import SynthConfig, synthesize

    if args.suite:
        from mocap.synth.suite import run_suite

        if not args.tier:
            raise InputError("--suite needs --tier (small, dev or full)")
        only = [t for t in args.takes.split(",") if t] if args.takes else None
        done = run_suite(args.suite, args.tier, args.out, only=only, progress=not args.quiet, force=args.force)
        total = sum(d["seconds"] for d in done)
        print(f"mocap synth: tier '{args.tier}': {len(done)} takes in {total / 60:.1f} min -> {args.out}")
        return 0
    like = LIKE[args.like] if args.like else {}
    width = args.width or like.get("width", 960)
    height = args.height or like.get("height", 540)
    frames = args.frames
    if like.get("max_frames"):
        frames = min(frames, like["max_frames"])
    cfg = SynthConfig(motion=args.motion, cameras=args.cameras, frames=frames, seed=args.seed, width=width,
                      height=height, fps=args.fps, separation=args.separation, distance=args.distance,
                      light=args.light, shadows=args.shadows, blur=args.blur, shutter=args.shutter, crf=args.crf,
                      preset=args.preset, extend=args.extend, start=args.start, supersample=args.supersample,
                      noise=args.noise, bvh_scale=args.bvh_scale, max_offset=args.max_offset)
    s = synthesize(cfg, args.out, progress=not args.quiet, force=args.force)
    offs = ", ".join(f"{n} +{c['offset']}" for n, c in s["cameras"].items())
    print(f"mocap synth: wrote {args.out}: {cfg.cameras} cameras ({offs}), {cfg.frames} frames at "
          f"{cfg.width}x{cfg.height}, fit residual {s['truth']['fit_residual_cm_mean']:.2f} cm, "
          f"{s['timing']['total_s']:.0f} s")
    return 0
