"""A whole tracking run: config, take, actor, appearance models, the frame loop, the result.

The loop checkpoints every few frames (atomically), so a crash or Ctrl-C loses no finished
frame and ``resume=True`` continues with the same random state.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from mocap.body import BodyModel
from mocap.config import save_config, to_dict
from mocap.errors import InputError
from mocap.take import Take
from mocap.track.appearance import build_appearance
from mocap.track.config import TrackConfig
from mocap.track.tracker import Tracker


@dataclass
class TrackRequest:
    """What the command line asks of a run."""

    take: Path
    out: Path
    cameras: list[str] | None = None
    frames: tuple[int, int | None] = (0, None)
    init: str = "auto"  # auto | gt
    shape: str = "init"  # init | default
    resume: bool = False
    overlays: bool = True
    progress: bool = True
    scale: float = 1.0  # read the videos downscaled by this factor (intrinsics follow)


def parse_frames(text: str | None) -> tuple[int, int | None]:
    """``"A:B"`` (B exclusive, either may be empty) -> (A, B)."""
    if not text:
        return 0, None
    try:
        a, b = text.split(":")
        return int(a or 0), (int(b) if b else None)
    except ValueError:
        raise InputError(f"--frames must look like A:B, got '{text}'") from None


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda asked but no CUDA device is available")
    return torch.device(name)


def key_frame_poses(take: Take, model: BodyModel, frames: list[int], init_mode: str) -> dict[int, torch.Tensor]:
    """Registered poses at the key frames: init.json's, or on synthetic takes gt/motion.npz's."""
    poses: dict[int, torch.Tensor] = {}
    for k in take.init["keyframes"]:
        poses[int(k["frame"])] = model.pose_from_dict(k["pose"])
    missing = [f for f in frames if f not in poses]
    if missing and init_mode == "gt":
        gt = np.load(take.path / "gt" / "motion.npz")
        index = list(gt["frame_index"])
        for f in missing:
            if f in index:
                poses[f] = torch.as_tensor(gt["pose"][index.index(f)], dtype=model.dtype)
    missing = [f for f in frames if f not in poses]
    if missing:
        raise InputError(f"no registered pose for key frame {missing[0]} (add it to init.json)")
    return {f: poses[f] for f in frames}


def track(req: TrackRequest, cfg: TrackConfig) -> dict:
    """Run the tracker; write the contract's result folder. Returns a short summary."""
    from mocap.results import Checkpoint, write_motion_bvh, write_motion_npz, write_take_overlays, write_timing

    device = resolve_device(cfg.device)
    take = Take.open(req.take, cameras=req.cameras, init=req.init, scale=req.scale)
    if take.init is None:
        raise InputError(f"{req.take} has no init.json (run `mocap init`, or --init gt on a synthetic take)")
    shape = take.init.get("shape", {}).get("phenotype", {}) if req.shape == "init" else {}
    model = BodyModel.create(shape, triangles=cfg.body.triangles, device=device)
    first = req.frames[0]
    last = take.num_frames if req.frames[1] is None else min(req.frames[1], take.num_frames)
    if not 0 <= first < last:
        raise InputError(f"--frames {first}:{last} is empty for a take of {take.num_frames} frames")
    req.out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, req.out / "config.yaml")

    init_frames = [int(k["frame"]) for k in take.init["keyframes"]]
    key_frames = sorted(set(cfg.keyframes.frames or init_frames[:1]))
    t_app = time.perf_counter()
    key_poses = key_frame_poses(take, model, key_frames, req.init)
    appearance = build_appearance(
        model, take, key_poses, cfg.foreground, cfg.background if cfg.use_background else None, cfg.warp
    )
    t_app = time.perf_counter() - t_app

    generator = torch.Generator().manual_seed(cfg.seed)
    tracker = Tracker(take, model, appearance, cfg, generator)
    kp_offsets = tracker.calibrate_keypoints(key_poses)
    tracker.set_stand_height(key_poses)
    ckpt = Checkpoint(req.out / "checkpoint.pt", to_dict(cfg) | {"take": str(req.take), "frames": [first, last]})
    state = ckpt.load() if req.resume else None
    results: list[dict] = []
    if state is not None:
        results = state["frames"]
        generator.set_state(state["rng"])
        tracker._energy_history = list(state.get("energies", []))
    # the start pose: the registered pose at the first frame, or the nearest earlier key frame
    start_pose = key_poses.get(first)
    if start_pose is None:
        start_pose = model.pose_from_dict(take.init["keyframes"][0]["pose"])
    history = [start_pose] + [torch.as_tensor(r["pose"]) for r in results]
    for r in results:  # a resumed run replays the finished frames (the foot-contact anchors)
        tracker.observe_pose(torch.as_tensor(r["pose"]))
    done = {r["t"] for r in results}
    bar = tqdm(range(first, last), desc="track", unit="frame", disable=not req.progress, initial=len(done))
    try:
        for t in range(first, last):
            if t in done:
                continue
            prev_t = results[-1]["t"] if results else None
            if t == first and t in key_poses:
                fr = _registered(tracker, t, key_poses[t])
            else:
                fr = tracker.track_frame(t, history[-4:], prev_t)
            history.append(fr.pose)
            tracker.observe_pose(fr.pose)
            results.append({
                "t": t, "pose": fr.pose.tolist(), "uncertainty": fr.uncertainty.tolist(),
                "energy": fr.energy, "lost": fr.lost, "recovered": fr.recovered, "seconds": fr.seconds,
                "confidence": fr.confidence, "reinit": fr.reinit, "contact_feet": fr.contact_feet,
                "refined": fr.refined,
            })
            bar.update(1)
            bar.set_postfix(E=f"{fr.energy:.3f}", spf=f"{fr.seconds.get('total', 0):.1f}s")
            if len(results) % cfg.checkpoint_every == 0:
                ckpt.save({"frames": results, "rng": generator.get_state(), "energies": tracker._energy_history})
    finally:
        bar.close()
        tracker.close()
        if results:
            ckpt.save({"frames": results, "rng": generator.get_state(), "energies": tracker._energy_history})

    poses = torch.tensor([r["pose"] for r in results], dtype=model.dtype)
    unc = torch.tensor([r["uncertainty"] for r in results], dtype=model.dtype)
    index = np.array([r["t"] for r in results])
    write_motion_npz(req.out / "motion.npz", model, poses, index, unc, {"phenotype": model.phenotype})
    write_motion_bvh(req.out / "motion.bvh", model, poses, take.cameras[0].fps or 30.0)
    tracked = [r for r in results if r["seconds"]]
    stages = {}
    for r in tracked:
        for k, v in r["seconds"].items():
            stages[k] = stages.get(k, 0.0) + v
    n = max(len(tracked), 1)
    stages["appearance"] = t_app  # built once, spread over the tracked frames like the rest
    write_timing(req.out / "timing.json", n, stages, str(device))
    per_frame = {k: v / n for k, v in stages.items()}
    lost = [r["t"] for r in results if r["lost"]]
    recovered = [r["t"] for r in results if r["recovered"]]
    (req.out / "frames.json").write_text(json.dumps({
        "frame_index": [r["t"] for r in results], "lost": lost, "recovered": recovered,
        # lost frames: the candidate kept ("tracked", "wide" sampling or "keypoints")
        "reinit": {str(r["t"]): r.get("reinit", "") for r in results if r["lost"]},
        "energy": [r["energy"] for r in results], "confidence": [r.get("confidence", 1.0) for r in results],
        "contact_feet": [r.get("contact_feet", 0) for r in results],  # feet pinned by the contact term
        # whether the refined pose was kept (None: frames of a checkpoint written before this field)
        "refined": [r.get("refined") for r in results],
        # the key frames' keypoint offsets (cm, COCO-17 order), when the keypoint term fitted them
        "keypoint_offsets_cm": None if kp_offsets is None else (kp_offsets * 100).round(decimals=2).tolist(),
    }))
    if req.overlays:
        out = model(poses)
        write_take_overlays(req.out, take, out.vertices, model.faces, out.joints, index)
    take.close()
    return {"frames": len(results), "seconds_per_frame": per_frame.get("total", 0.0), "lost": lost, "recovered": recovered}


def _registered(tracker: Tracker, t: int, pose: torch.Tensor):
    """The first frame is the registered key frame pose itself (the paper's initialization)."""
    from mocap.track.tracker import FrameResult

    return FrameResult(t, pose.clone(), torch.zeros(39), float("nan"), False, False, {})
