"""``mocap eval OUT --gt TAKE``: score a result against a synthetic take's ground truth."""

from __future__ import annotations

import argparse

HELP = "score a result against ground truth (marker error, MPJPE), writes OUT/metrics.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", metavar="OUT", help="result folder (with motion.npz)")
    parser.add_argument("--gt", metavar="TAKE", required=True, help="take folder with gt/")
    parser.add_argument("--lost-cm", type=float, default=10.0,
                        help="a frame with a larger marker error counts as lost (default 10)")
    parser.add_argument("--no-plot", action="store_true", help="do not write marker_error.png")
    parser.add_argument("--align-cameras", metavar="CAMERAS_JSON", default=None,
                        help="the result was tracked with these (estimated) cameras: carry it into the "
                        "truth's world by their similarity to the take's true cameras first")


def format_summary(m: dict) -> str:
    """A few lines for the terminal."""
    def f(x) -> str:
        return "n/a" if x is None else f"{x:.2f}"

    me, kp = m["marker_error_cm"], m["mpjpe_cm"]
    lines = [
        f"frames {m['first_frame']}..{m['last_frame']} ({m['frames']}), {m['markers']} markers",
        f"marker error  mean {f(me['mean'])} cm  median {f(me['median'])} cm  max {f(me['max'])} cm",
        f"MPJPE (COCO-17) mean {f(kp['mean'])} cm  root-relative {f(m['mpjpe_root_relative_cm']['mean'])} cm",
        f"lost frames (> {m['lost_threshold_cm']:g} cm): {m['lost_frames']}",
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from mocap.errors import InputError
    from mocap.evaluate.evaluate import evaluate

    if not args.lost_cm > 0:
        raise InputError(f"--lost-cm must be positive, got {args.lost_cm}")
    metrics = evaluate(args.out, args.gt, lost_cm=args.lost_cm, plot=not args.no_plot, align_cameras=args.align_cameras)
    print(format_summary(metrics))
    if "alignment" in metrics:
        a = metrics["alignment"]
        print(f"aligned by the cameras: scale {a['scale']:.4f}, rotation {a['rotation_deg']:.2f} deg, "
              f"{a['camera_frames']} camera frames")
    print(f"wrote {Path(args.out) / 'metrics.json'}")
    return 0
