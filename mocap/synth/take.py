"""Writing a whole synthetic take: motion -> true actor -> cameras, set, light -> videos and truth.

:func:`synthesize` is what ``mocap synth`` runs. Everything random comes from ``SeedSequence
(seed)``, split into independent streams per component, so one seed gives identical files.

Time: the take's timeline has frames t = 0 .. T-1. Camera NAME's video starts earlier, at
t = -offsets[NAME] (its frame i is t = i - offsets[NAME]); before t = 0 the actor holds the
frame-0 pose, as in the capture protocol, and at t = -FLASH_LEAD a flash of len(FLASH) frames
lights every video at the same real time. ``cameras.json`` has one pose per video frame and
``gt/masks/NAME/%06d.png`` one mask per video frame; ``gt/*.npz`` cover t = 0 .. T-1.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from mocap.errors import InputError
from mocap.synth.light import FLASH, FLASH_LEAD

#: Phenotype ranges of the drawn actors (anny parameters in [0, 1], 0.5 = the tracker's template).
PHENOTYPE_RANGES = {"gender": (0.0, 1.0), "age": (0.35, 0.75), "muscle": (0.2, 0.8), "weight": (0.2, 0.8),
                    "height": (0.15, 0.85), "proportions": (0.25, 0.75)}


@dataclass
class SynthConfig:
    """What a take is made of (``mocap synth`` options)."""

    motion: str = "builtin"
    cameras: int = 2
    frames: int = 150
    seed: int = 0
    width: int = 960
    height: int = 540
    fps: float = 60.0
    separation: float = 15.0
    distance: float = 3.5
    light: str = "steady"
    shadows: bool = False
    blur: int = 0
    shutter: float = 0.5
    crf: int = 23
    preset: str = "medium"
    extend: str = "loop"
    start: float = 0.0
    supersample: int = 1
    noise: float = 1.0
    bvh_scale: float | None = None
    max_offset: int = 30
    phenotype: dict | None = None
    name: str = ""

    def check(self) -> "SynthConfig":
        if self.cameras not in (1, 2, 3):
            raise InputError(f"--cameras must be 1, 2 or 3, got {self.cameras}")
        if self.frames < 1:
            raise InputError(f"--frames must be at least 1, got {self.frames}")
        if self.width < 16 or self.height < 16 or self.width % 2 or self.height % 2:
            raise InputError(f"video size must be even and at least 16x16, got {self.width}x{self.height}")
        if not 1.0 <= self.fps <= 240.0:
            raise InputError(f"--fps must be within 1 to 240, got {self.fps}")
        if not 5.0 <= self.separation <= 30.0:
            raise InputError(f"--separation must be within 5 to 30 degrees, got {self.separation}")
        if not 2.0 <= self.distance <= 6.0:
            raise InputError(f"--distance must be within 2 to 6 m, got {self.distance}")
        if not 0 <= self.crf <= 51:
            raise InputError(f"--crf must be within 0 to 51, got {self.crf}")
        if self.supersample not in (1, 2, 3):
            raise InputError(f"--supersample must be 1, 2 or 3, got {self.supersample}")
        if self.blur < 0 or self.blur > 16:
            raise InputError(f"--blur (sub-frames) must be within 0 to 16, got {self.blur}")
        if self.max_offset < 2:
            raise InputError(f"max offset must be at least 2 frames, got {self.max_offset}")
        if self.start < 0:
            raise InputError(f"--start must be >= 0 seconds, got {self.start}")
        return self


def draw_phenotype(rng: np.random.Generator) -> dict[str, float]:
    """An actor shape clearly away from the tracker's default template (all 0.5)."""
    while True:
        ph = {k: float(rng.uniform(*r)) for k, r in PHENOTYPE_RANGES.items()}
        if np.linalg.norm(np.array(list(ph.values())) - 0.5) >= 0.3:
            return ph


def motion_path(motion: str) -> Path:
    """The BVH file of a ``--motion`` value ("builtin" is the packaged walk)."""
    from mocap.motion import DEFAULT_MOTION

    if motion in ("", "builtin", "default", "builtin:default_walk"):
        return DEFAULT_MOTION
    p = Path(motion)
    if not p.is_file():
        raise InputError(f"motion file not found: {motion}")
    return p


def prepare_clip(cfg: SynthConfig):
    """The clip of the take: read, at the video rate, from ``start``, exactly ``frames`` long."""
    from mocap.motion import extend, load_clip, resample

    clip = resample(load_clip(motion_path(cfg.motion), scale=cfg.bvh_scale), cfg.fps)
    s = int(round(cfg.start * cfg.fps))
    if s >= clip.num_frames - 1:
        raise InputError(f"--start {cfg.start} s is beyond the clip ({clip.duration:.2f} s)")
    if s:
        clip = clip.frames(slice(s, None))
        clip.notes.append(f"starts {cfg.start:g} s into the clip")
    return extend(clip, cfg.frames, cfg.extend)


def _bar(total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="frame", disable=not enabled, leave=False, dynamic_ncols=True)


def synthesize(cfg: SynthConfig, out: str | Path, progress: bool = True, force: bool = False) -> dict:
    """Render a take into folder ``out``; returns a summary (also written to ``out/synth.json``)."""
    from mocap.body import BodyModel, anny_source
    from mocap.cameras import Camera, CameraSet, write_cameras_json
    from mocap.motion.drive import AnnyDriver, coco_keypoints, joint_positions
    from mocap.motion.fit import fit_poses, root_start
    from mocap.synth.appearance import ActorLook, draw_outfit
    from mocap.synth.camera_paths import fit_distance, make_paths, phone_intrinsics
    from mocap.synth.light import make_lighting
    from mocap.synth.markers import place_markers
    from mocap.synth.render import Canvas, TakeRenderer
    from mocap.synth.scene import build_scene
    from mocap.synth.sensor import Sensor, canvas_for
    from mocap.synth.truth import write_truth
    from mocap.synth.video import H264Writer

    cfg.check()
    out = Path(out)
    if (out / "cameras.json").exists() and not force:
        raise InputError(f"{out} already holds a take (use --force to overwrite it)")
    t0 = time.perf_counter()
    timing: dict[str, float] = {}
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(int(cfg.seed)).spawn(8)]
    r_shape, r_outfit, r_scene, r_cams, r_light, r_sensor, r_sync, _ = streams
    notes: list[str] = []

    # --- motion and the true actor
    clip = prepare_clip(cfg)
    notes += clip.notes
    phenotype = anny_source.check_phenotype(cfg.phenotype) if cfg.phenotype else draw_phenotype(r_shape)
    driver = AnnyDriver(phenotype)
    body = driver.drive(clip)
    full = anny_source.full_rest(phenotype)
    model = BodyModel.create(phenotype)
    T = cfg.frames
    verts_full = body.vertices.float()  # (T, N, 3)
    true_verts = verts_full[:, model.full_index]
    joints = joint_positions(body).float()
    keypoints = coco_keypoints(body).float()
    timing["actor_s"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    with _bar(T, "fit 39 DoFs", progress) as bar:
        start = root_start(model, body.pelvis_R[0], body.heads[0, 0])
        fit = fit_poses(model, true_verts, joints, progress=bar.update, start=start)
    timing["fit_s"] = time.perf_counter() - t1

    # --- sync: every video starts before the timeline; the flash sits before t = 0
    C = cfg.cameras
    names = [f"cam{i + 1}" for i in range(C)]
    extra = r_sync.choice(np.arange(2, cfg.max_offset + 1), size=C, replace=C > cfg.max_offset - 1)
    offsets = {n: int(FLASH_LEAD + e) for n, e in zip(names, extra)}
    first = -max(offsets.values())
    n_total = T - first
    t_frames = np.arange(first, T)

    # --- cameras
    intr = [phone_intrinsics(r_cams, cfg.width, cfg.height) for _ in range(C)]
    d_min = max(fit_distance(i) for i in intr)
    distance = cfg.distance
    if distance < d_min:
        notes.append(f"camera distance {cfg.distance:g} m raised to {d_min:.2f} m to keep the whole body in view")
        distance = d_min
    pelvis = joints[:, 0].double().numpy()
    track = np.concatenate([np.repeat(pelvis[:1], -first, 0), pelvis])  # (n_total, 3)
    paths = make_paths(r_cams, track, first, cfg.fps, C, cfg.separation, min(distance, 6.0), min(d_min, 6.0))
    cam_R, cam_t = zip(*[p.pose(t_frames / cfg.fps) for p in paths])  # per camera (n_total, 3, 3)

    # --- look, set, light
    outfit = draw_outfit(r_outfit)
    notes += outfit.notes
    look = ActorLook(full["vertices"].numpy(), full["weights"].numpy(), full["bone_names"],
                     full["heads"].numpy(), full["tails"].numpy(), outfit, r_outfit)
    scene = build_scene(r_scene, track[:, :2], outfit.colours["shirt"], outfit.colours["trousers"],
                        keep_clear=min(distance, 6.0) * 1.1 + 2.5)
    notes += scene.notes
    light = make_lighting(r_light, first, n_total, cfg.fps, cfg.light, cfg.shadows)
    notes += light.notes
    origins, sizes = zip(*[canvas_for(i) for i in intr])
    size = (max(s[0] for s in sizes), max(s[1] for s in sizes))
    K = torch.as_tensor(np.stack([i.K for i in intr]), dtype=torch.float32)
    canvas = Canvas(torch.as_tensor(np.stack(origins)), size, cfg.supersample)
    renderer = TakeRenderer(scene, full["faces"], look, light, K, canvas)
    sensors = [Sensor(r_sensor, intr[c], origins[c], size, cfg.fps, cfg.supersample, cfg.noise, cfg.seed, c)
               for c in range(C)]

    # --- render
    (out / "videos").mkdir(parents=True, exist_ok=True)
    mask_dirs = [out / "gt" / "masks" / n for n in names]
    for d in mask_dirs:
        d.mkdir(parents=True, exist_ok=True)
    writers = [H264Writer(out / "videos" / f"{n}.mp4", cfg.width, cfg.height, cfg.fps, cfg.crf, cfg.preset)
               for n in names]
    px = size[0] * size[1] * cfg.supersample ** 2 * C * max(1, cfg.blur)
    batch = int(max(1, min(8, 2.0e6 // px)))
    t2 = time.perf_counter()
    from mocap.motion.fit import single_thread

    try:
        with _bar(n_total, f"render {C} camera{'s' if C > 1 else ''}", progress) as bar, single_thread():
            for a in range(0, n_total, batch):
                ks = list(range(a, min(a + batch, n_total)))
                rad, mask = _render_batch(renderer, paths, verts_full, t_frames, ks, cfg)
                for j, k in enumerate(ks):
                    t = int(t_frames[k])
                    for c, n in enumerate(names):
                        v = t + offsets[n]
                        if v < 0:
                            continue
                        img, m = sensors[c].develop(rad[j, c].numpy(), mask[j, c].numpy(), v)
                        writers[c].write(img)
                        cv2.imwrite(str(mask_dirs[c] / f"{v:06d}.png"), m)
                bar.update(len(ks))
    finally:
        for w in writers:
            w.close()
    timing["render_s"] = time.perf_counter() - t2

    # --- calibration and sync files
    cams = []
    for c, n in enumerate(names):
        o = offsets[n]
        sl = slice(-first - o, None)  # video frame 0 is timeline frame -o
        cams.append(Camera(n, cfg.width, cfg.height, cfg.fps, intr[c].K, intr[c].dist, cam_R[c][sl], cam_t[c][sl]))
    write_cameras_json(out / "cameras.json", CameraSet(cams))
    sync = {"offsets": offsets,
            "flash": {"timeline_frame": -FLASH_LEAD, "frames": len(FLASH),
                      "note": "the flash starts at video frame offsets[NAME] - 8 in every video"}}
    (out / "sync.json").write_text(json.dumps(sync, indent=2) + "\n", encoding="utf-8")

    # --- ground truth
    markers = place_markers(model.rest.double().numpy(), model.faces.numpy(), full["bone_names"],
                            full["heads"].numpy(), full["tails"].numpy())
    truth = write_truth(out / "gt", phenotype, fit.pose, fit.residual_cm, fit.joint_residual_cm, joints,
                        keypoints, true_verts, model.faces, markers)

    summary = {
        "config": dataclasses.asdict(cfg),
        "motion_file": str(motion_path(cfg.motion).name),
        "phenotype": phenotype,
        "frames": T,
        "cameras": {n: {"offset": offsets[n], "video_frames": T + offsets[n],
                        "fov_deg": float(np.degrees(2 * np.arctan(cfg.width / 2 / intr[c].K[0, 0])))}
                    for c, n in enumerate(names)},
        "distance_m": float(distance),
        "truth": truth,
        "notes": notes,
    }
    (out / "synth.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    timing["total_s"] = time.perf_counter() - t0
    return {**summary, "timing": timing}


def _actor_at(verts_full: torch.Tensor, t: float, fps: float) -> torch.Tensor:
    """Actor vertices at a (fractional) timeline time in frames, holding frame 0 before it."""
    T = verts_full.shape[0]
    x = min(max(t, 0.0), T - 1.0)
    i = int(np.floor(x))
    j = min(i + 1, T - 1)
    w = x - i
    return verts_full[i] if w == 0 else verts_full[i] * (1 - w) + verts_full[j] * w


def _render_batch(renderer, paths, verts_full, t_frames, ks, cfg):
    """Radiance (B, C, H, W, 3) and actor masks (B, C, H, W) of timeline frames t_frames[ks]."""
    S = max(1, cfg.blur)
    S += 1 - S % 2  # odd: one sub-frame at the frame's own time, where masks and cameras are
    offs = list(np.linspace(-0.5, 0.5, S)) if S > 1 else [0.0]
    acc = None
    mask = None
    for o in offs:
        tt = np.array([t_frames[k] + o * cfg.shutter for k in ks], dtype=np.float64)
        actor = torch.stack([_actor_at(verts_full, float(x), cfg.fps) for x in tt])
        Rs, ts = zip(*[p.pose(tt / cfg.fps) for p in paths])
        R = torch.as_tensor(np.stack(Rs, 1), dtype=torch.float32)
        t = torch.as_tensor(np.stack(ts, 1), dtype=torch.float32)
        fr = renderer.render(actor, R, t, ks)
        acc = fr.radiance if acc is None else acc + fr.radiance
        if abs(o) < 1e-9:
            mask = fr.actor
    return acc / len(offs), mask
