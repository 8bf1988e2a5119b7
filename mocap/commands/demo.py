"""``mocap demo``: the main job on the embedded default.

Generates a short built-in synthetic two-camera handheld take (the packaged CMU walk excerpt on
a seeded anny actor), tracks it end to end with the true cameras and the true frame-0 pose,
evaluates it, and prints the marker error and the seconds per frame. It uses a reduced config
(labelled in what it prints) so that it finishes in a few minutes on a 2-core CPU.
"""

from __future__ import annotations

import json
from pathlib import Path

HELP = "the main job: synthesize a short 2-camera take, track it, print marker error and s/frame"

#: The demo's reduced settings, on top of the paper's config (everything else as the paper).
DEMO_OVERRIDES = [
    "sampler.isa.iterations=15",  # paper: 25
    "window.stride=2",
]


def add_arguments(p) -> None:
    p.add_argument("--out", type=Path, default=Path("mocap-demo"), help="output folder (default ./mocap-demo)")
    p.add_argument("--frames", type=int, default=24, help="frames of the take (default 24)")
    p.add_argument("--seed", type=int, default=0, help="seed of the take and of the tracker")
    p.add_argument("--paper", action="store_true", help="use the paper's full settings instead of the reduced ones")
    p.add_argument("--resume", action="store_true", help="continue an interrupted demo")


def run(args) -> int:
    from mocap.config import load_config
    from mocap.evaluate import evaluate
    from mocap.synth.take import SynthConfig, synthesize
    from mocap.track.config import TrackConfig
    from mocap.track.run import TrackRequest, track

    out: Path = args.out
    take = out / "take"
    result = out / "result"
    if not (take / "gt" / "motion.npz").is_file():
        print(f"[1/3] synthesizing a 2-camera handheld take ({args.frames} frames, 480x270) -> {take}")
        synthesize(SynthConfig(motion="builtin", cameras=2, frames=args.frames, seed=args.seed,
                               width=480, height=270, name="demo"), take, force=True)
    else:
        print(f"[1/3] reusing the take in {take}")
    overrides = [] if args.paper else list(DEMO_OVERRIDES)
    overrides.append(f"seed={args.seed}")
    label = "paper settings" if args.paper else "reduced config: " + ", ".join(DEMO_OVERRIDES)
    if args.paper:
        from mocap.track.config import PAPER_OVERRIDES

        overrides = list(PAPER_OVERRIDES) + overrides
    else:
        from mocap.track.keypoints import keypoints_available

        if not keypoints_available():  # the plain install has no MediaPipe: the generative energy alone
            overrides.append("keypoints.weight=0")
            label += ", keypoints.weight=0 (MediaPipe not installed)"
    print(f"[2/3] tracking with true cameras and true frame-0 pose and shape ({label})")
    cfg = load_config(TrackConfig, None, overrides)
    summary = track(TrackRequest(take=take, out=result, init="gt", resume=args.resume), cfg)
    print("[3/3] evaluating against the ground truth")
    metrics = evaluate(result, take)
    me = metrics["marker_error_cm"]
    print(f"marker error: mean {me['mean']:.2f} cm, median {me['median']:.2f} cm, max {me['max']:.2f} cm "
          f"over {metrics['frames']} frames; MPJPE {metrics['mpjpe_cm']['mean']:.2f} cm")
    print(f"seconds per frame: {summary['seconds_per_frame']:.2f} s on {json.loads((result / 'timing.json').read_text())['device']} ({label})")
    print(f"results: {result} (motion.npz, motion.bvh, overlays/, metrics.json, marker_error.png)")
    return 0
