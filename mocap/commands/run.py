"""``mocap run VIDEO... --out OUT``: everything from raw videos, no manual step.

Stages, each skipped when its output exists (``--redo STAGE`` redoes it and the stages that use
its output, :data:`DOWNSTREAM`):

1. ``videos``    OUT/take/videos/NAME.mp4 (NAME = the video's file stem): linked, or re-encoded
   upright / downscaled (``--width``) / resampled (``--fps``) onto one constant-rate timeline
   (:mod:`mocap.sync.timeline`); OUT/take/footage.json records what was done.
2. ``sync``      OUT/take/sync.json by ``mocap sync`` (the flash), or ``--offsets`` by hand.
3. ``calibrate`` OUT/take/cameras.json: ``--calibration FILE`` (COLMAP model, Qualisys .qca.txt,
   cameras.json; cameras matched by video file stem, intrinsics rescaled to the videos), else
   ``mocap calibrate`` (SfM).
4. ``init``      OUT/take/init.json: ``--init-file FILE``, else ``mocap init``.
5. ``track``     OUT/result/ by ``mocap track`` (``--config``, ``--set``, ``--frames`` go to it);
   an interrupted track is resumed from its checkpoint.
6. ``eval``      OUT/result/metrics.json by ``mocap eval`` when there is ground truth: ``--gt
   TAKE``, or the take the videos come from (``TAKE/videos/*.mp4`` next to ``TAKE/gt/``), and
   only when that take's sync offsets equal the ones found (one timeline).

The stages are called through the command line (``mocap.cli.main``), so this depends only on
the verbs' contract; a verb that is not available in this version stops the run with one line
(exit 3) saying how to get past it.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

HELP = "everything from raw videos: sync -> calibrate -> init -> track (-> eval), resumable per stage"

STAGES = ("videos", "sync", "calibrate", "init", "track", "eval")
#: what each stage's output feeds: redoing a stage redoes these too (the calibration is per
#: video frame, so it does not depend on the sync offsets; everything depends on the videos)
DOWNSTREAM = {
    "videos": STAGES[1:],
    "sync": ("init", "track", "eval"),
    "calibrate": ("init", "track", "eval"),
    "init": ("track", "eval"),
    "track": ("eval",),
    "eval": (),
}


def add_arguments(p) -> None:
    p.add_argument("videos", nargs="+", type=Path, metavar="VIDEO", help="one video per camera (named by file stem)")
    p.add_argument("--out", type=Path, required=True, help="output folder: OUT/take (the take) and OUT/result")
    p.add_argument("--calibration", type=Path, default=None, metavar="FILE",
                   help="use this calibration (COLMAP model, Qualisys .qca.txt, cameras.json) instead of SfM")
    p.add_argument("--calibrate-method", choices=("sfm", "people"), default="sfm",
                   help="without --calibration: sfm (moving cameras, default) or people (still cameras from the "
                        "actor's keypoints), passed to mocap calibrate --method")
    p.add_argument("--config", type=Path, default=None, help="tracker config (YAML/TOML), passed to mocap track")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="tracker config override (repeatable)")
    p.add_argument("--frames", default=None, metavar="A:B", help="timeline frames to track (B exclusive)")
    p.add_argument("--offsets", default=None, metavar="NAME=FRAMES,...", help="sync offsets by hand instead of the flash")
    p.add_argument("--init-file", type=Path, default=None, metavar="FILE", help="use this init.json instead of mocap init")
    p.add_argument("--init-set", action="append", default=[], metavar="KEY=VALUE",
                   help="mocap init setting override (repeatable), e.g. silhouette.steps=4")
    p.add_argument("--gt", type=Path, default=None, metavar="TAKE", help="score the result against this take's gt/")
    p.add_argument("--width", type=int, default=None,
                   help="downscale wider videos to this width (the paper works at 960); intrinsics follow")
    p.add_argument("--fps", type=float, default=None, help="resample every video to this frame rate (one timeline)")
    p.add_argument("--redo", action="append", default=[], choices=STAGES + ("all",),
                   help="redo this stage and the ones that use its output, even when their outputs exist (repeatable)")
    p.add_argument("--stop-after", choices=STAGES, default=None, metavar="STAGE",
                   help=f"stop after this stage ({', '.join(STAGES)}), e.g. to check the calibration first")
    p.add_argument("--copy", action="store_true", help="copy the videos that need no re-encoding instead of linking them")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default=None, help="passed to mocap track")
    p.add_argument("--no-overlays", action="store_true", help="passed to mocap track")


class _Stop(Exception):
    """A stage could not run; ``code`` is the exit code (its message is already printed)."""

    def __init__(self, code: int):
        super().__init__(code)
        self.code = code


def run(args) -> int:
    from mocap.errors import InputError

    out: Path = args.out
    take, result = out / "take", out / "result"
    sources = _sources(args.videos)
    redo = set(STAGES) if "all" in args.redo else set(args.redo)
    for s in list(redo):
        redo.update(DOWNSTREAM[s])
    if args.calibration is not None and not args.calibration.exists():
        raise InputError(f"--calibration: {args.calibration} not found")
    if args.init_file is not None and not args.init_file.is_file():
        raise InputError(f"--init-file: {args.init_file} not found")
    take.mkdir(parents=True, exist_ok=True)
    try:
        _clear(redo, take, result)
        last = STAGES.index(args.stop_after) if args.stop_after else len(STAGES) - 1
        step = _Steps(last + 1)
        stages = [
            lambda: _stage_videos(step, args, sources, take),
            lambda: _stage_sync(step, args, take),
            lambda: _stage_calibrate(step, args, take),
            lambda: _stage_init(step, args, take),
            lambda: _stage_track(step, args, take, result),
            lambda: _stage_eval(step, args, take, result, sources),
        ]
        for stage in stages[: last + 1]:
            stage()
    except _Stop as e:
        return e.code
    if last < len(STAGES) - 1:
        print(f"stopped after {STAGES[last]}: take {take} (rerun without --stop-after to go on)")
    else:
        print(f"done: take {take}, result {result}")
    return 0


# ---- the stages -----------------------------------------------------------------------------
class _Steps:
    def __init__(self, n: int):
        self.n, self.i = n, 0

    def __call__(self, name: str, text: str) -> None:
        self.i += 1
        print(f"[{self.i}/{self.n}] {name}: {text}", flush=True)


def _outputs(stage: str, take: Path, result: Path) -> list[Path]:
    return {
        "videos": [take / "videos", take / "footage.json"],
        "sync": [take / "sync.json"],
        "calibrate": [take / "cameras.json"],
        "init": [take / "init.json"],
        "track": [result],
        "eval": [result / "metrics.json", result / "marker_error.png"],
    }[stage]


def _clear(stages: set[str], take: Path, result: Path) -> None:
    """Remove the outputs of these stages (``--redo``)."""
    for stage in stages:
        for p in _outputs(stage, take, result):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            elif p.exists() or p.is_symlink():
                p.unlink()


def _sources(videos: list[Path]) -> dict[str, Path]:
    from mocap.errors import InputError
    from mocap.take import VIDEO_SUFFIXES

    out: dict[str, Path] = {}
    for v in videos:
        if not v.is_file():
            raise InputError(f"video not found: {v}")
        if v.suffix.lower() not in VIDEO_SUFFIXES:
            raise InputError(f"{v}: not a video file ({', '.join(VIDEO_SUFFIXES)})")
        if v.stem in out:
            raise InputError(f"two videos are named '{v.stem}' ({out[v.stem]}, {v}); camera names come from file stems")
        out[v.stem] = v.resolve()
    return out


def _stage_videos(step, args, sources: dict[str, Path], take: Path) -> None:
    from mocap.errors import InputError
    from mocap.sync.timeline import normalize_video, plan_video
    from mocap.take import check_common_rate

    record = take / "footage.json"
    wanted = {"sources": {n: str(p) for n, p in sources.items()}, "width": args.width, "fps": args.fps}
    if record.is_file():
        have = json.loads(record.read_text())
        if {k: have.get(k) for k in wanted} != wanted:
            raise InputError(f"{take} was made from other videos or options ({record}); use another --out or --redo videos")
        step("videos", f"kept ({len(sources)} cameras in {take / 'videos'})")
        return
    plans = {n: plan_video(p, args.width, args.fps) for n, p in sources.items()}
    if args.fps is None:
        check_common_rate({n: pl.info for n, pl in plans.items()})
    vdir = take / "videos"
    if vdir.exists():
        shutil.rmtree(vdir)
    vdir.mkdir(parents=True)
    step("videos", f"{len(plans)} cameras -> {vdir}")
    made = {}
    for n, pl in plans.items():
        dst = vdir / (f"{n}.mp4" if pl.reencode else f"{n}{pl.source.suffix.lower()}")
        if pl.reencode:
            frames = normalize_video(pl, dst)
            how = "re-encoded: " + ", ".join(pl.reasons)
        else:
            frames = pl.info.num_frames
            if args.copy:
                shutil.copy2(pl.source, dst)
                how = "copied"
            else:
                try:
                    os.symlink(pl.source, dst)
                    how = "linked"
                except OSError:
                    shutil.copy2(pl.source, dst)
                    how = "copied"
        print(f"  {n}: {pl.width}x{pl.height}, {pl.fps:.4g} fps, {frames} frames ({how})")
        made[n] = {"video": dst.name, "width": pl.width, "height": pl.height, "fps": pl.fps, "frames": frames,
                   "source_size": [pl.info.width, pl.info.height], "rotation": pl.info.rotation,
                   "source_fps": pl.info.fps, "how": how}
    record.write_text(json.dumps(wanted | {"videos": made}, indent=2) + "\n", encoding="utf-8")


def _stage_sync(step, args, take: Path) -> None:
    if (take / "sync.json").is_file():
        step("sync", f"kept {take / 'sync.json'}")
        return
    step("sync", "offsets given by hand" if args.offsets else "finding the flash in every video")
    argv = ["sync", str(take)] + (["--offsets", args.offsets] if args.offsets else [])
    _call(argv, "sync")


def _stage_calibrate(step, args, take: Path) -> None:
    if (take / "cameras.json").is_file():
        step("calibrate", f"kept {take / 'cameras.json'}")
        return
    if args.calibration is not None:
        step("calibrate", f"importing {args.calibration} (cameras matched by video file stem)")
        from mocap.cameras import write_cameras_json

        cams = fit_calibration(args.calibration, json.loads((take / "footage.json").read_text())["videos"])
        write_cameras_json(take / "cameras.json", cams)
        return
    if args.calibrate_method == "people":
        step("calibrate", "still cameras from the actor's keypoints (mocap calibrate --method people)")
    else:
        step("calibrate", "structure from motion (mocap calibrate)")
    _call(["calibrate", str(take), "--method", args.calibrate_method], "calibrate",
          hint="pass --calibration FILE to use an existing calibration")


def _stage_init(step, args, take: Path) -> None:
    if (take / "init.json").is_file():
        step("init", f"kept {take / 'init.json'}")
        return
    if args.init_file is not None:
        step("init", f"using {args.init_file}")
        shutil.copyfile(args.init_file, take / "init.json")
        return
    step("init", "pose at the key frames and actor shape (mocap init)")
    argv = ["init", str(take)] + (["--track-config", str(args.config)] if args.config is not None else [])
    for s in args.init_set:
        argv += ["--set", s]
    _call(argv, "init", hint="pass --init-file FILE to give init.json")


def _stage_track(step, args, take: Path, result: Path) -> None:
    if (result / "motion.npz").is_file():
        step("track", f"kept {result / 'motion.npz'}")
        return
    argv = ["track", str(take), "--out", str(result)]
    if args.config is not None:
        argv += ["--config", str(args.config)]
    for s in args.set:
        argv += ["--set", s]
    if args.frames:
        argv += ["--frames", args.frames]
    if args.device:
        argv += ["--device", args.device]
    if args.no_overlays:
        argv.append("--no-overlays")
    resume = (result / "checkpoint.pt").is_file()
    if resume:
        argv.append("--resume")
    step("track", "resuming from the checkpoint" if resume else f"tracking -> {result}")
    _call(argv, "track")


def _stage_eval(step, args, take: Path, result: Path, sources: dict[str, Path]) -> None:
    gt = args.gt if args.gt is not None else _source_take(sources)
    if gt is None:
        step("eval", "skipped (no ground truth: --gt TAKE for a synthetic take)")
        return
    if not (gt / "gt" / "motion.npz").is_file():
        from mocap.errors import InputError

        raise InputError(f"--gt {gt}: no gt/motion.npz there")
    ours = json.loads((take / "sync.json").read_text())["offsets"]
    theirs_file = gt / "sync.json"
    theirs = json.loads(theirs_file.read_text())["offsets"] if theirs_file.is_file() else {n: 0 for n in ours}
    if any(theirs.get(n) != o for n, o in ours.items()):
        step("eval", f"skipped: the offsets found {ours} differ from {gt}'s {theirs}, so the timelines differ")
        return
    if (result / "metrics.json").is_file():
        step("eval", f"kept {result / 'metrics.json'}")
        return
    # our cameras' world (SfM, or an imported calibration) is the truth's only up to a similarity:
    # the cameras, not the body, say which (mocap.evaluate.align)
    step("eval", f"scoring against {gt / 'gt'}, aligned by the cameras")
    _call(["eval", str(result), "--gt", str(gt), "--align-cameras", str(take / "cameras.json")], "eval")


# ---- helpers --------------------------------------------------------------------------------
def _call(argv: list[str], stage: str, hint: str = "") -> None:
    """Run one verb through the command line; raise _Stop with its exit code when it fails."""
    from mocap.cli import main

    try:
        code = main(argv)
    except SystemExit as e:  # argparse rejected what we passed
        code = e.code if isinstance(e.code, int) else 2
    if code == 3:
        print(f"mocap run: stage '{stage}' needs `mocap {argv[0]}`, which is not available in this version"
              + (f"; {hint}" if hint else ""), file=sys.stderr)
        raise _Stop(3)
    if code != 0:
        raise _Stop(code)


def _source_take(sources: dict[str, Path]) -> Path | None:
    """The take folder the videos come from when they all lie in one TAKE/videos/ with a TAKE/gt/."""
    parents = {p.parent for p in sources.values()}
    if len(parents) != 1:
        return None
    vdir = parents.pop()
    take = vdir.parent
    return take if vdir.name == "videos" and (take / "gt" / "motion.npz").is_file() else None


def fit_calibration(path: Path, videos: dict[str, dict]):
    """The cameras of calibration ``path`` for the take's videos {NAME: footage.json entry}:
    matched by name (the video's file stem), resized to the videos' size when the calibration
    was made at another scale of the same frame, frame rate set to the videos'.

    Raises CalibrationError naming the camera when one is missing or does not fit.
    """
    from mocap.cameras import CameraSet, calibration_kind, import_calibration
    from mocap.errors import CalibrationError

    kind = calibration_kind(path)
    options: dict = {}
    if kind == "colmap":  # COLMAP holds no frame rate
        options["fps"] = float(next(iter(videos.values()))["fps"])
    elif kind == "qualisys":  # the .qca.txt states the sensor window; the source videos give the real sizes
        options["video_sizes"] = {n: tuple(v["source_size"]) for n, v in videos.items()}
        options["fps"] = {n: float(v["fps"]) for n, v in videos.items()}
        options["find_videos"] = False
    cs = import_calibration(path, **options)
    cams = []
    for name, v in videos.items():
        if name not in cs:
            raise CalibrationError(f"{path}: no camera '{name}' (cameras: {', '.join(cs.names)}); "
                                   "cameras are matched by video file stem")
        cam = cs[name]
        w, h = int(v["width"]), int(v["height"])
        if (cam.width, cam.height) != (w, h):
            if abs(cam.width / w - cam.height / h) > 0.01 * cam.width / w:
                turned = " (the video's rotation metadata is applied)" if v.get("rotation") else ""
                raise CalibrationError(f"{path}: camera '{name}' is {cam.width}x{cam.height}, its video "
                                       f"{w}x{h}{turned}: not one frame at another scale")
            cam = cam.resized(w, h)
        if cam.is_moving:
            if abs(v["fps"] - v["source_fps"]) > 0.01 * v["fps"]:
                raise CalibrationError(f"{path}: camera '{name}' is moving (one pose per video frame); "
                                       "its video cannot be resampled (drop --fps)")
            if cam.num_frames < int(v["frames"]):
                raise CalibrationError(f"{path}: camera '{name}' has {cam.num_frames} calibrated frames, "
                                       f"its video {v['frames']}")
        cams.append(cam.replace(fps=float(v["fps"])))
    return CameraSet(cams, up=cs.up)
