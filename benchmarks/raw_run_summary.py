"""Summarize a ``mocap run`` from raw videos against the synthetic take it was made from.

    python benchmarks/raw_run_summary.py RUN_OUT TRUTH_TAKE --out benchmarks/results/raw_walk100.json \
        [--reference RESULT_DIR]

RUN_OUT is ``mocap run``'s ``--out`` (``take/`` and ``result/``, the result scored by the run's eval
stage with ``--align-cameras``); TRUTH_TAKE the synthetic take whose videos it was given.
``--reference`` names a result of the same frames tracked with the true cameras, shape and
frame-0 pose (e.g. a ``tracker_dev`` run): its error is written beside ours for the same frames.
The script measures nothing itself: it gathers what the stages wrote and compares it to the truth.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _read(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def summarize(run_out: Path, truth: Path, reference: Path | None = None) -> dict:
    from mocap.calibrate.benchmark import _actor_distance, compare_calibrations
    from mocap.cameras import read_cameras_json

    take, result = run_out / "take", run_out / "result"
    metrics = _read(result / "metrics.json")
    frames = _read(result / "frames.json")
    timing = _read(result / "timing.json")
    init = _read(take / "init.json")
    true_rig = read_cameras_json(truth / "cameras.json")
    per_frame = [round(float(e), 2) for e in metrics["marker_error_cm"]["per_frame"]]
    out = {
        "what": "mocap run on the take's videos only: flash sync, pycolmap SfM, mocap init, tracking "
                "with the default config, eval aligned by the cameras (mocap eval --align-cameras)",
        "truth_take": str(truth),
        "sync": {"found": _read(take / "sync.json")["offsets"], "truth": _read(truth / "sync.json")["offsets"]},
        "calibration_vs_truth": compare_calibrations(read_cameras_json(take / "cameras.json"), true_rig,
                                                     _actor_distance(truth, true_rig)),
        "calibration_report": {k: _read(take / "calibration_report.json").get(k)
                               for k in ("world", "reprojection_error_px", "seconds")},
        "init_phenotype": init["shape"]["phenotype"],
        "init_report": init.get("report", {}).get("limbs", {}),
        "true_phenotype": _read(truth / "synth.json")["phenotype"],
        "alignment": metrics.get("alignment"),
        "frames": metrics["frames"],
        "marker_error_cm": {k: round(float(metrics["marker_error_cm"][k]), 2) for k in ("mean", "median", "max")},
        "per_frame_cm": per_frame,
        "mpjpe_cm": round(float(metrics["mpjpe_cm"]["mean"]), 2),
        "lost_frames_gt_10cm": int(sum(e > 10 for e in per_frame)),
        "judged_lost": int(sum(bool(x) for x in frames["lost"])),
        "seconds_per_frame": {k: round(float(v), 2) for k, v in timing["seconds_per_frame"].items()},
    }
    if reference is not None:
        ref = _read(reference / "metrics.json")
        idx = {int(f): float(e) for f, e in zip(ref["frame_index"], ref["marker_error_cm"]["per_frame"])}
        same = np.array([idx[int(f)] for f in metrics["frame_index"] if int(f) in idx])
        out["same_frames_true_cameras_true_init_and_shape"] = {
            "source": str(reference),
            "marker_error_cm": {"mean": round(float(same.mean()), 2), "median": round(float(np.median(same)), 2),
                                "max": round(float(same.max()), 2)},
            "lost_frames_gt_10cm": int((same > 10).sum()), "frames": int(same.size),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_out", type=Path)
    ap.add_argument("truth", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--reference", type=Path, default=None)
    ap.add_argument("--machine", default="2-core CPU, one thread, shared with one other tracking run")
    args = ap.parse_args(argv)
    for need in (args.run_out / "result" / "metrics.json", args.truth / "gt" / "motion.npz"):
        if not need.is_file():
            print(f"raw_run_summary: {need} is missing", file=sys.stderr)
            return 2
    res = summarize(args.run_out, args.truth, args.reference)
    res["machine"] = args.machine
    args.out.write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    me = res["marker_error_cm"]
    print(f"{args.out}: {res['frames']} frames, marker error {me['mean']} / {me['max']} cm, "
          f"{res['lost_frames_gt_10cm']} > 10 cm, {res['seconds_per_frame']['total']} s/frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
