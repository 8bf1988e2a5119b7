"""``mocap calibrate TAKE``: moving-camera calibration by structure from motion, still cameras from
the actor's keypoints (``--method people``), or ``--import``.

Writes ``TAKE/cameras.json`` (the contract's format, one pose per video frame) and the side report
``TAKE/calibration_report.json`` (which frames were sampled, how each frame was registered: "sfm",
"pnp" or "interpolated", the world's scale source, residuals, seconds). See :mod:`mocap.calibrate`.
"""

from __future__ import annotations

from pathlib import Path

from mocap.errors import InputError

HELP = "moving-camera calibration of a take (structure from motion) or --import an existing one"


def add_arguments(p) -> None:
    p.add_argument("take", type=Path, help="the take folder (TAKE/videos/NAME.mp4 ...)")
    p.add_argument("--import", dest="import_file", type=Path, metavar="FILE",
                   help="convert this calibration instead (COLMAP model folder, Qualisys .qca.txt, cameras.json)")
    p.add_argument("--fps", type=float, help="with --import: frame rate for COLMAP/Qualisys (default: the videos')")
    p.add_argument("--out", type=Path, help="where to write (default TAKE/cameras.json)")
    p.add_argument("--force", action="store_true", help="overwrite an existing cameras.json")
    p.add_argument("--method", choices=("sfm", "people"), default="sfm",
                   help="sfm: structure from motion of the background (moving cameras, default); people: still "
                        "cameras from the actor's body keypoints seen at the same instants (wide baselines, e.g. a "
                        "lab; needs mediapipe and synchronized videos, 3 or more cameras advised)")
    g = p.add_argument_group("structure from motion")
    g.add_argument("--every", type=int, help="sample every k-th video frame (default: --max-frames spread evenly)")
    g.add_argument("--max-frames", type=int, default=None,
                   help="sampled frames per video (default 15; 100 with --method people)")
    g.add_argument("--width", type=int, default=None,
                   help="working width in pixels (default 480; 540 with --method people)")
    g.add_argument("--mask", default="auto", choices=("auto", "segmenter", "motion", "none"),
                   help="how the person is kept out of the features (default auto: segmenter if mediapipe is "
                        "installed, else motion)")
    g.add_argument("--camera-model", default="RADIAL",
                   help="COLMAP camera model per video (default RADIAL; SIMPLE_RADIAL, OPENCV, ...)")
    g.add_argument("--mapper", default="global", choices=("global", "incremental"),
                   help="pycolmap's global (GLOMAP, default) or incremental mapper")
    g.add_argument("--refine-principal-point", action="store_true", help="free cx, cy in a final bundle adjustment")
    g.add_argument("--cameras", help="only these videos, comma separated")
    g.add_argument("--work", type=Path, help="keep COLMAP's database, images and model (WORK/sparse/best) here")
    g.add_argument("--seed", type=int, default=0, help="seed of COLMAP's RANSAC and the ground plane")
    g.add_argument("--threads", type=int, default=2, help="CPU threads for COLMAP (default 2)")
    w = p.add_argument_group("world frame")
    w.add_argument("--actor-height", type=float, metavar="M",
                   help="the actor's height in metres, sets the metric scale (default 1.70 when no --scale-distance)")
    w.add_argument("--scale-distance", metavar="A:F,B:F=M",
                   help="metric scale from a known distance between two camera centres, e.g. cam1:0,cam2:0=1.2")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    take: Path = args.take
    out: Path = args.out or take / "cameras.json"
    if not take.is_dir():
        raise InputError(f"take folder not found: {take}")
    if out.exists() and not args.force:
        raise InputError(f"{out} exists (use --force to overwrite it, or --out)")
    if args.import_file is not None:
        from mocap.calibrate.convert import import_take_calibration

        rig = import_take_calibration(take, args.import_file, out=out, fps=args.fps)
        kinds = ", ".join(f"{c.name} ({'moving, %d frames' % c.num_frames if c.is_moving else 'still'})" for c in rig)
        print(f"mocap calibrate: imported {args.import_file} -> {out}: {kinds}")
        return 0

    if args.method == "people":
        return _people(args, take, out)
    from mocap.calibrate import CalibrateOptions, SfmOptions, calibrate_take

    if args.threads < 1:
        raise InputError(f"--threads must be >= 1, got {args.threads}")
    sfm = SfmOptions(camera_model=args.camera_model.upper(), refine_principal_point=args.refine_principal_point,
                     threads=args.threads, seed=args.seed, mapper=args.mapper)
    opts = CalibrateOptions(every=args.every, max_frames=args.max_frames or 15, width=args.width or 480, mask=args.mask,
                            actor_height=args.actor_height, scale_distance=args.scale_distance,
                            cameras=[c.strip() for c in args.cameras.split(",")] if args.cameras else None,
                            work=str(args.work) if args.work else None, sfm=sfm, progress=not args.quiet)
    rig, report = calibrate_take(take, out=out, options=opts)
    regs = "; ".join(
        f"{n}: {c['registration']['sfm']} sfm + {c['registration']['pnp']} pnp + "
        f"{c['registration']['interpolated']} interpolated of {c['video_frames']}"
        for n, c in report["cameras"].items()
    )
    world = report["world"]
    scale = world["scale_from"] + (" (1.70 m assumed; give --actor-height)" if world.get("actor_height_assumed") else "")
    print(f"mocap calibrate: wrote {out}: {regs}; reprojection {report['reprojection_error_px']:.2f} px; "
          f"scale from {scale}; {report['seconds']['total']:.0f} s")
    return 0


def _people(args, take: Path, out: Path) -> int:
    from mocap.calibrate.people import calibrate_take_people

    if args.every is not None and args.every < 1:
        raise InputError(f"--every must be >= 1, got {args.every}")
    if args.max_frames is not None and args.max_frames < 10:
        raise InputError(f"--max-frames must be >= 10 with --method people, got {args.max_frames}")
    cams = [c.strip() for c in args.cameras.split(",")] if args.cameras else None
    _, report = calibrate_take_people(take, out, every=args.every, max_frames=args.max_frames or 100,
                                      width=args.width or 540, actor_height=args.actor_height,
                                      cameras=cams, progress=not args.quiet)
    per = "; ".join(f"{n}: f {c['focal_px_working']:.0f} px, {c['median_reprojection_px']:.1f} px median residual"
                    for n, c in report["cameras"].items())
    assumed = " (1.70 m assumed; give --actor-height)" if report["world"].get("actor_height_assumed") else ""
    print(f"mocap calibrate: wrote {out} (still cameras from the actor's keypoints, {report['timeline_frames']} "
          f"frames): {per}; scale from the actor's height{assumed}; {report['seconds']['total']:.0f} s")
    return 0
