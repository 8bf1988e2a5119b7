"""Structure from motion over the sampled frames of all videos together (pycolmap 4.x).

Steps (all on the CPU):

1. the sampled frames are written as ``WORK/images/NAME/%06d.jpg`` (the number is the video frame)
   and their person masks as ``WORK/masks/NAME/%06d.jpg.png`` (COLMAP's naming: 0 = no features);
2. SIFT features (``pycolmap.extract_features``) with ``CameraMode.PER_FOLDER``: one intrinsic
   model per video, shared by its frames;
3. matching of an explicit pair list (``pycolmap.match_image_pairs``): within each video the
   ``overlap`` following sampled frames (sequential), across videos every pair of sampled frames;
   each pair geometrically verified;
4. ``pycolmap.global_mapping`` (GLOMAP: rotation averaging, global positioning, bundle adjustment;
   the default) or ``pycolmap.incremental_mapping`` (incremental registration, triangulation, local
   and global bundle adjustment); the model with the most registered images is kept; a final
   global bundle adjustment with the principal points freed when ``refine_principal_point``.

Pixel conventions: COLMAP puts the pixel centre at +0.5; everything handed out here is OpenCV's
(integer = centre) at the working size.
"""

from __future__ import annotations

import contextlib
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from mocap.cameras import colmap_intrinsics
from mocap.errors import CalibrationError

from .frames import VideoFrames

__all__ = ["SfmOptions", "SfmResult", "run_sfm", "image_name"]


@dataclass
class SfmOptions:
    """camera_model: COLMAP model of every video (SIMPLE_RADIAL, RADIAL, OPENCV, ...);
    max_features: SIFT features per image; overlap: sequential neighbours matched within a video;
    cross: match across videos; refine_principal_point: free cx, cy in the final bundle adjustment;
    init_min_tri_angle: degrees, the initial pair's triangulation angle; focal_prior_hfov: the
    horizontal field of view (degrees) of the initial focal length (a phone's main camera in video:
    about 63 to 72); affine_features: affine-covariant DSP-SIFT (COLMAP's estimate_affine_shape +
    domain_size_pooling; measured: 160-250 verified matches between handheld views 20 deg apart on
    blurred ground texture where plain SIFT found 20-45, at 4x the extraction time); refine_focal: let bundle adjustment refine it (incremental mapper); mapper: "global"
    (GLOMAP: rotation averaging, global positioning, bundle adjustment) or "incremental" (COLMAP's);
    measured on a 3-camera take (cameras 20 deg apart, ground-dominated views): global registered all
    27 sampled frames within 0.2-0.5 deg and focal lengths within 1.5 % in 21 s, incremental split it
    into two models with 20 deg errors in 321 s; threads; seed."""

    camera_model: str = "RADIAL"
    max_features: int = 4096
    overlap: int = 6
    cross: bool = True
    refine_principal_point: bool = False
    init_min_tri_angle: float = 8.0
    focal_prior_hfov: float = 67.0
    affine_features: bool = True
    mapper: str = "global"
    refine_focal: bool = True
    threads: int = 2
    seed: int = 0


@dataclass
class SfmResult:
    """The kept reconstruction, in COLMAP's arbitrary world and scale.

    K, dist: {name: (3, 3), (5,)} OpenCV convention at the working size; model: {name: COLMAP model};
    poses: {name: {frame: (R (3, 3), t (3,))}} world-to-camera of the registered sampled frames;
    obs: {(name, frame): (uv (n, 2) float64 OpenCV pixels, point_id (n,) int64)};
    points: {point_id: xyz (3,)}; errors: {point_id: reprojection error px};
    num_images: images given to the mapper; reprojection_error: mean px; reconstruction: pycolmap's.
    """

    K: dict[str, np.ndarray]
    dist: dict[str, np.ndarray]
    model: dict[str, str]
    poses: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]]
    obs: dict[tuple[str, int], tuple[np.ndarray, np.ndarray]]
    points: dict[int, np.ndarray]
    errors: dict[int, float]
    num_images: int
    reprojection_error: float
    reconstruction: object = field(repr=False, default=None)

    def point_array(self) -> tuple[np.ndarray, np.ndarray]:
        """(ids (P,), xyz (P, 3)) of all 3D points."""
        ids = np.array(sorted(self.points), dtype=np.int64)
        return ids, np.stack([self.points[i] for i in ids]) if len(ids) else np.zeros((0, 3))


def image_name(name: str, frame: int) -> str:
    return f"{name}/{frame:06d}.jpg"


@contextlib.contextmanager
def _quiet_colmap():
    """COLMAP logs every step through glog on fd 2; keep warnings and errors only."""
    import pycolmap

    old = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 1
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = old


def _pairs(videos: list[VideoFrames], overlap: int, cross: bool) -> list[tuple[str, str]]:
    pairs = []
    for v in videos:
        names = [image_name(v.name, f) for f in v.sampled]
        for a in range(len(names)):
            for b in range(a + 1, min(len(names), a + 1 + overlap)):
                pairs.append((names[a], names[b]))
    if cross:
        for i, va in enumerate(videos):
            for vb in videos[i + 1:]:
                for fa in va.sampled:
                    for fb in vb.sampled:
                        pairs.append((image_name(va.name, fa), image_name(vb.name, fb)))
    return pairs


def run_sfm(videos: list[VideoFrames], masks: dict[tuple[str, int], np.ndarray], work: Path,
            opts: SfmOptions, progress=None) -> SfmResult:
    """See :func:`_run_sfm`; pycolmap's own exceptions become a one-line CalibrationError."""
    try:
        return _run_sfm(videos, masks, work, opts, progress)
    except (RuntimeError, ValueError, OSError) as e:
        first = (str(e).strip().splitlines() or [e.__class__.__name__])[0]
        raise CalibrationError(f"structure from motion failed: {first}") from None


def _run_sfm(videos: list[VideoFrames], masks: dict[tuple[str, int], np.ndarray], work: Path,
             opts: SfmOptions, progress=None) -> SfmResult:
    """Reconstruct the sampled frames of ``videos`` (masks: {(name, frame): (h, w) uint8, 0 = ignore}).

    ``progress(stage: str)`` is called before each step. Raises CalibrationError when the videos
    do not come together in one model.
    """
    import pycolmap

    say = progress or (lambda s: None)
    work = Path(work)
    img_dir, mask_dir, db_path, sparse = work / "images", work / "masks", work / "database.db", work / "sparse"
    for p in (img_dir, mask_dir, sparse):
        shutil.rmtree(p, ignore_errors=True)
    if db_path.exists():
        db_path.unlink()
    names = []
    for v in videos:
        (img_dir / v.name).mkdir(parents=True)
        (mask_dir / v.name).mkdir(parents=True)
        for f in v.sampled:
            nm = image_name(v.name, f)
            cv2.imwrite(str(img_dir / nm), cv2.cvtColor(v.colour[f], cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
            m = masks.get((v.name, f))
            if m is None:
                m = np.full(v.colour[f].shape[:2], 255, np.uint8)
            cv2.imwrite(str(mask_dir / (nm + ".png")), m)
            names.append(nm)

    pycolmap.set_random_seed(int(opts.seed))
    with _quiet_colmap():
        say("features")
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = opts.camera_model
        reader.mask_path = str(mask_dir)
        # COLMAP's initial focal length is factor * max(w, h); videos are landscape or portrait
        reader.default_focal_length_factor = float(0.5 / np.tan(np.radians(opts.focal_prior_hfov) / 2))
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.num_threads = opts.threads
        extraction.sift.max_num_features = opts.max_features
        extraction.sift.estimate_affine_shape = bool(opts.affine_features)
        extraction.sift.domain_size_pooling = bool(opts.affine_features)
        pycolmap.extract_features(db_path, img_dir, image_names=names, camera_mode=pycolmap.CameraMode.PER_FOLDER,
                                  reader_options=reader, extraction_options=extraction, device=pycolmap.Device.cpu)

        say("matching")
        pairs = _pairs(videos, opts.overlap, opts.cross)
        pair_file = work / "pairs.txt"
        pair_file.write_text("".join(f"{a} {b}\n" for a, b in pairs))
        matching = pycolmap.FeatureMatchingOptions()
        matching.num_threads = opts.threads
        pairing = pycolmap.ImportedPairingOptions()
        pairing.match_list_path = str(pair_file)
        verification = pycolmap.TwoViewGeometryOptions()
        verification.ransac.random_seed = int(opts.seed)
        pycolmap.match_image_pairs(db_path, matching_options=matching, pairing_options=pairing,
                                   verification_options=verification, device=pycolmap.Device.cpu)

        say("mapping")
        mopts = pycolmap.IncrementalPipelineOptions()
        mopts.num_threads = opts.threads
        mopts.random_seed = int(opts.seed)
        mopts.multiple_models = True
        mopts.min_model_size = 3
        mopts.extract_colors = False
        mopts.ba_refine_focal_length = bool(opts.refine_focal)
        # a new image is registered with its video's current intrinsics (the prior, or what the
        # bundle adjustments made of it); PnP with a free focal length on a few points can run
        # away (measured: f 40 % short on a 3-camera take) and split the model
        mopts.mapper.abs_pose_refine_focal_length = False
        mopts.mapper.abs_pose_refine_extra_params = False
        mopts.mapper.init_min_tri_angle = float(opts.init_min_tri_angle)
        mopts.mapper.num_threads = opts.threads
        mopts.mapper.random_seed = int(opts.seed)
        sparse.mkdir(parents=True)
        if opts.mapper == "global":
            gopts = pycolmap.GlobalPipelineOptions()
            gopts.num_threads = opts.threads
            gopts.random_seed = int(opts.seed)
            gopts.min_model_size = 3
            gopts.mapper.num_threads = opts.threads
            gopts.mapper.random_seed = int(opts.seed)
            gopts.mapper.bundle_adjustment.refine_focal_length = bool(opts.refine_focal)
            recs = pycolmap.global_mapping(db_path, img_dir, sparse, gopts)
        elif opts.mapper == "incremental":
            recs = pycolmap.incremental_mapping(db_path, img_dir, sparse, mopts)
        else:
            raise CalibrationError(f"mapper must be 'global' or 'incremental', got {opts.mapper!r}")
        if not recs:
            raise CalibrationError("structure from motion found no initial image pair (too little texture "
                                   "or camera motion); try more frames (--every/--max-frames) or a larger --width")
        rec = max(recs.values(), key=lambda r: r.num_reg_images())

        if opts.refine_principal_point:
            say("bundle adjustment")
            ba = pycolmap.BundleAdjustmentOptions()
            ba.refine_principal_point = True
            ba.refine_focal_length = True
            ba.refine_extra_params = True
            pycolmap.bundle_adjustment(rec, ba)
        (sparse / "best").mkdir()
        rec.write_binary(str(sparse / "best"))

    return _collect(rec, videos, len(names))


def _collect(rec, videos: list[VideoFrames], num_images: int) -> SfmResult:
    by_name = {v.name: v for v in videos}
    K, dist, model, poses, obs = {}, {}, {}, {}, {}
    for img in rec.images.values():
        if not img.has_pose:
            continue
        name, stem = img.name.split("/")
        frame = int(Path(stem).stem)
        cam = rec.cameras[img.camera_id]
        if name not in K:
            K[name], dist[name] = colmap_intrinsics(cam.model.name, cam.params)
            model[name] = cam.model.name
        M = np.asarray(img.cam_from_world().matrix(), dtype=np.float64)
        poses.setdefault(name, {})[frame] = (M[:, :3].copy(), M[:, 3].copy())
        uv, ids = [], []
        for p in img.points2D:
            if p.has_point3D():
                uv.append(np.asarray(p.xy, dtype=np.float64) - 0.5)
                ids.append(p.point3D_id)
        obs[(name, frame)] = (np.asarray(uv).reshape(-1, 2), np.asarray(ids, dtype=np.int64))
    missing = [n for n in by_name if n not in poses]
    if missing:
        raise CalibrationError(
            f"structure from motion could not join video '{missing[0]}' to the others (no common background "
            "features); try more frames (--every/--max-frames), a larger --width, or --import a calibration"
        )
    points = {int(pid): np.asarray(p.xyz, dtype=np.float64) for pid, p in rec.points3D.items()}
    errors = {int(pid): float(p.error) for pid, p in rec.points3D.items()}
    return SfmResult(K=K, dist=dist, model=model, poses=poses, obs=obs, points=points, errors=errors,
                     num_images=num_images, reprojection_error=float(rec.compute_mean_reprojection_error()),
                     reconstruction=rec)
