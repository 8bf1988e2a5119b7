"""``mocap bench track``: seconds per frame of the tracker, by stage, and its marker error.

A built-in synthetic 2-camera take (the packaged walk, seed 0) is made once into the project
cache and tracked with the default config (the paper's 25 ISA iterations and 2n + 40 particles)
from the true frame-0 pose and shape. The figures are measured, per stage, as the tracker's own
timers report them (``timing.json``); the marker error is ``mocap eval``'s.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import torch


def _take(frames: int, width: int, height: int) -> Path:
    """The benchmark take in the cache (made on first use, reused after)."""
    from mocap.body.anny_source import cache_dir
    from mocap.synth.take import SynthConfig, synthesize

    path = Path(cache_dir()) / f"bench_take_walk_{frames}f_{width}x{height}"
    if not (path / "gt" / "motion.npz").is_file():
        tmp = path.with_name(path.name + ".partial")
        shutil.rmtree(tmp, ignore_errors=True)
        synthesize(SynthConfig(motion="builtin", cameras=2, frames=frames, seed=0, width=width, height=height,
                               name="bench"), tmp, force=True, progress=False)
        shutil.rmtree(path, ignore_errors=True)
        os.replace(tmp, path)
    return path


def run(quick: bool = False, device: str = "cpu") -> dict:
    """Track the benchmark take; returns s/frame per stage, marker error and the settings used."""
    from mocap.config import load_config
    from mocap.evaluate import evaluate
    from mocap.track.config import TrackConfig
    from mocap.track.run import TrackRequest, track

    frames, (w, h) = (6, (320, 180)) if quick else (16, (480, 270))
    take = _take(frames, w, h)
    cfg = load_config(TrackConfig, None, [f"device={device}"])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "result"
        summary = track(TrackRequest(take=take, out=out, init="gt", overlays=False, progress=False), cfg)
        timing = json.loads((out / "timing.json").read_text())
        metrics = evaluate(out, take, plot=False)
    spf = timing["seconds_per_frame"]
    return {
        "take": f"built-in walk, 2 cameras, {frames} frames, {w}x{h}",
        "config": "default (25 ISA iterations, 2n+40 particles, stride 2)",
        "threads": torch.get_num_threads(),
        "device": timing["device"],
        "frames_tracked": timing["frames"],
        "seconds_per_frame": spf["total"],
        "seconds_per_frame_by_stage": {k: round(v, 3) for k, v in spf.items()},
        "marker_error_cm_mean": metrics["marker_error_cm"]["mean"],
        "marker_error_cm_max": metrics["marker_error_cm"]["max"],
        "lost_frames": summary["lost"],
    }
