"""``mocap track TAKE --config CFG --out OUT [--cameras a,b] [--frames A:B]``."""

from __future__ import annotations

from pathlib import Path

HELP = "track a take (appearance models from the key frames, then every frame)"


def add_arguments(p) -> None:
    p.add_argument("take", type=Path, help="take folder (videos/, cameras.json, init.json ...)")
    p.add_argument("--config", type=Path, default=None, help="YAML/TOML config (default: built-in defaults)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key, e.g. energy.lambda_vv=0.5")
    p.add_argument("--out", type=Path, required=True, help="result folder")
    p.add_argument("--cameras", default=None, help="comma-separated camera names to use")
    p.add_argument("--frames", default=None, help="timeline frames A:B (B exclusive)")
    p.add_argument("--init", choices=["auto", "gt"], default="auto", help="gt: take gt/init.json (synthetic takes)")
    p.add_argument("--shape", choices=["init", "default"], default="init", help="default: keep the template shape")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default=None, help="overrides the config's device")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--no-overlays", action="store_true", help="skip the overlay videos")
    p.add_argument("--scale", type=float, default=1.0,
                   help="read the videos downscaled by this factor (0.5: 1920x1080 -> 960x540, the paper's size)")


def run(args) -> int:
    from mocap.config import load_config
    from mocap.track.config import TrackConfig
    from mocap.track.run import TrackRequest, parse_frames, track

    overrides = list(args.set) + ([f"device={args.device}"] if args.device else [])
    cfg = load_config(TrackConfig, args.config, overrides)
    req = TrackRequest(
        take=args.take, out=args.out,
        cameras=args.cameras.split(",") if args.cameras else None,
        frames=parse_frames(args.frames), init=args.init, shape=args.shape,
        resume=args.resume, overlays=not args.no_overlays, scale=args.scale,
    )
    summary = track(req, cfg)
    print(f"tracked {summary['frames']} frames, {summary['seconds_per_frame']:.2f} s/frame, "
          f"lost {len(summary['lost'])}, recovered {len(summary['recovered'])} -> {args.out}")
    return 0
