"""Accuracy of ``mocap init`` on synthetic takes against their ground truth.

For each take: the automatic initialization at the given key frames, then

* MPJPE (cm) of the initial pose: COCO-17 keypoints of our actor and pose against
  ``gt/motion.npz`` ``keypoints_coco17``, and the same over the 23 skeleton ``joints``;
* the pelvis (root) position error (cm);
* the height error: standing height of our phenotype's rest mesh minus the true one's (cm),
  next to the template's (anny's average, what ``--shape default`` tracks with);
* the phenotype values against ``gt/init.json``, and the seconds per stage.

Run: ``python -m mocap.init.benchmark TAKE [TAKE ...] --frames 0,15 --out benchmarks/results/init.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from mocap.errors import InputError, MocapError

__all__ = ["measure_take", "main"]


def measure_take(path: Path, frames: list[int], cfg=None, progress: bool = False) -> dict:
    """Initialize one synthetic take and score it against gt/ (see the module doc)."""
    from mocap.init.config import InitConfig
    from mocap.init.pipeline import initialize
    from mocap.init.shape import stature
    from mocap.take import Take

    path = Path(path)
    gt_file, gt_init_file = path / "gt" / "motion.npz", path / "gt" / "init.json"
    if not gt_file.is_file() or not gt_init_file.is_file():
        raise InputError(f"{path} has no gt/motion.npz and gt/init.json (a synthetic take is needed)")
    gt = np.load(gt_file)
    gt_shape = json.loads(gt_init_file.read_text())["shape"]["phenotype"]
    index = [int(i) for i in gt["frame_index"]]
    bad = [f for f in frames if f not in index]
    if bad:
        raise InputError(f"{path}: frame {bad[0]} has no ground truth")
    rows = [index.index(f) for f in frames]
    take = Take.open(path, init="none")
    t0 = time.perf_counter()
    res = initialize(take, frames, cfg or InitConfig(), progress=progress)
    seconds = time.perf_counter() - t0
    take.close()
    with torch.no_grad():
        out = res.model(res.poses)
    kp_err = (out.keypoints.double() - torch.as_tensor(gt["keypoints_coco17"][rows]).double()).norm(dim=-1) * 100
    j_err = (out.joints.double() - torch.as_tensor(gt["joints"][rows]).double()).norm(dim=-1) * 100
    ph = res.document["shape"]["phenotype"]
    h_fit, h_true, h_template = stature(ph), stature(gt_shape), stature({})
    return {
        "take": str(path),
        "frames": frames,
        "mpjpe_cm": {"mean": float(kp_err.mean()), "per_frame": [round(float(v), 2) for v in kp_err.mean(-1)],
                     "per_keypoint": [round(float(v), 2) for v in kp_err.mean(0)]},
        "joints_mpjpe_cm": {"mean": float(j_err.mean()), "per_frame": [round(float(v), 2) for v in j_err.mean(-1)]},
        "pelvis_error_cm": [round(float(v), 2) for v in j_err[:, 0]],
        "height_cm": {"fitted": round(h_fit * 100, 2), "true": round(h_true * 100, 2),
                      "error": round((h_fit - h_true) * 100, 2),
                      "template_error": round((h_template - h_true) * 100, 2)},
        "phenotype": {"fitted": ph, "true": {k: round(float(v), 4) for k, v in gt_shape.items()}},
        "report": res.report,
        "seconds": round(seconds, 1),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mocap.init.benchmark", description=__doc__.splitlines()[0])
    p.add_argument("takes", nargs="+", type=Path, help="synthetic take folders")
    p.add_argument("--frames", default="0", help="key frames, comma separated (default 0)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/init.json"))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override an init setting")
    p.add_argument("--note", default="", help="free text stored with the figures (e.g. the machine load)")
    args = p.parse_args(argv)
    from mocap.config import load_config
    from mocap.init.config import InitConfig

    try:
        cfg = load_config(InitConfig, None, list(args.set))
        frames = [int(f) for f in args.frames.split(",")]
        takes = [measure_take(t, frames, cfg, progress=True) for t in args.takes]
    except (MocapError, ValueError) as e:
        print(f"init benchmark: error: {e}", file=sys.stderr)
        return 2
    summary = {
        "name": "init",
        "mpjpe_cm_mean": float(np.mean([t["mpjpe_cm"]["mean"] for t in takes])),
        "joints_mpjpe_cm_mean": float(np.mean([t["joints_mpjpe_cm"]["mean"] for t in takes])),
        "height_error_cm_mean_abs": float(np.mean([abs(t["height_cm"]["error"]) for t in takes])),
        "template_height_error_cm_mean_abs": float(np.mean([abs(t["height_cm"]["template_error"]) for t in takes])),
        "torch_threads": torch.get_num_threads(),
        "machine": f"{platform.machine()} {platform.system()}",
        "note": args.note,
        "takes": takes,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=1))
    for t in takes:
        print(f"{t['take']}: MPJPE {t['mpjpe_cm']['mean']:.1f} cm (joints {t['joints_mpjpe_cm']['mean']:.1f}), "
              f"height error {t['height_cm']['error']:+.1f} cm (template {t['height_cm']['template_error']:+.1f}), {t['seconds']:.0f} s")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
