"""``mocap synth``: a small take follows the contract, its truth matches its pixels, it is reproducible.

Layers: smoke (files) -> shapes (npz, json) -> errors (one-line, non-zero exit) -> accuracy (mask
IoU of the projected ground-truth mesh, markers on the body, flash frames vs sync offsets,
camera distances and separation, determinism).
"""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from mocap.cli import main
from mocap.synth.light import FLASH_LEAD

ARGS = ["synth", "--motion", "builtin", "--cameras", "2", "--frames", "14", "--seed", "7",
        "--width", "320", "--height", "180", "--max-offset", "8", "--light", "changing", "--shadows",
        "--separation", "20", "--quiet"]
T = 14


def _synth(out: Path, log: Path | None = None) -> None:
    """``mocap synth`` as a user runs it: its own process, stdout to a pipe or to the file ``log``."""
    cmd = [sys.executable, "-m", "mocap"] + ARGS + ["--out", str(out)]
    cwd = Path(__file__).resolve().parents[1]
    if log is None:
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    else:
        with open(log, "w") as f:
            r = subprocess.run(cmd, stdout=f, stderr=subprocess.PIPE, text=True, cwd=cwd)
    assert r.returncode == 0, r.stderr[-2000:]


@pytest.fixture(scope="module")
def take(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "take"
    _synth(out)
    return out


def _offsets(take: Path) -> dict:
    return json.loads((take / "sync.json").read_text())["offsets"]


def test_take_layout(take):
    for f in ["cameras.json", "sync.json", "gt/motion.npz", "gt/markers.npz", "gt/init.json",
              "videos/cam1.mp4", "videos/cam2.mp4"]:
        assert (take / f).is_file(), f
    from mocap.cameras import read_cameras_json

    cams = read_cameras_json(take / "cameras.json")
    for name, off in _offsets(take).items():
        assert off >= FLASH_LEAD + 2
        n_video = T + off
        assert cams[name].is_moving and cams[name].num_frames == n_video
        masks = sorted((take / "gt" / "masks" / name).glob("*.png"))
        assert len(masks) == n_video and masks[0].name == "000000.png"


def test_videos_are_h264(take):
    from mocap.synth.video import codec_name

    for name, off in _offsets(take).items():
        path = take / "videos" / f"{name}.mp4"
        assert codec_name(path) == "h264"
        cap = cv2.VideoCapture(str(path))
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == T + off
        ok, img = cap.read()
        assert ok and img.shape == (180, 320, 3)


def test_motion_truth_shapes(take, body):
    from mocap.body.skeleton import DOF_NAMES, JOINT_NAMES

    m = np.load(take / "gt" / "motion.npz")
    assert m["pose"].shape == (T, 39) and m["pose"].dtype == np.float32
    assert list(m["dof_names"]) == list(DOF_NAMES) and list(m["joint_names"]) == list(JOINT_NAMES)
    assert np.array_equal(m["frame_index"], np.arange(T))
    assert m["joints"].shape == (T, len(JOINT_NAMES), 3) and m["keypoints_coco17"].shape == (T, 17, 3)
    assert m["vertices"].shape == (T, body.num_vertices, 3) and m["faces"].shape == (5000, 3)
    assert np.array_equal(m["faces"], body.faces.numpy())
    assert not m["uncertainty"].any() and m["uncertainty"].shape == (T, 39)
    shape = json.loads(str(m["shape"]))
    assert set(shape["phenotype"]) == {"gender", "age", "muscle", "weight", "height", "proportions"}
    # the 39-DoF fit explains the true anny body to about a centimetre
    assert m["fit_residual_cm"].shape == (T,) and m["fit_residual_cm"].max() < 2.0
    # standing on the floor, z up
    assert abs(float(m["vertices"][..., 2].min())) < 0.05 and m["joints"][:, 4, 2].mean() > 1.3


def test_init_json(take):
    init = json.loads((take / "gt" / "init.json").read_text())
    ph = init["shape"]["phenotype"]
    # not the tracker's default template
    assert np.linalg.norm(np.array(list(ph.values())) - 0.5) >= 0.3
    kf = init["keyframes"][0]
    m = np.load(take / "gt" / "motion.npz")
    assert kf["frame"] == 0 and np.allclose([kf["pose"][n] for n in m["dof_names"]], m["pose"][0], atol=1e-6)


def test_markers_move_with_the_body(take):
    mk = np.load(take / "gt" / "markers.npz")
    m = np.load(take / "gt" / "motion.npz")
    P = mk["positions"]
    assert P.shape[0] == T and P.shape[1] >= 40 and len(mk["names"]) == P.shape[1]
    assert len(set(mk["names"].tolist())) == P.shape[1]
    # every marker is its (face, barycentric) point of the true mesh in every frame
    tri = m["vertices"][:, m["faces"][mk["face"]]]  # (T, M, 3, 3)
    assert np.abs((tri * mk["bary"][None, :, :, None]).sum(2) - P).max() < 1e-5
    assert (mk["bary"] >= -1e-6).all() and np.allclose(mk["bary"].sum(1), 1, atol=1e-5)
    # the pelvis markers travel with the pelvis
    names = list(mk["names"])
    asis = P[:, [names.index("LASI"), names.index("RASI")]].mean(1)
    d_marker = asis[-1] - asis[0]
    d_pelvis = m["joints"][-1, 0] - m["joints"][0, 0]
    assert np.linalg.norm(d_pelvis) > 0.1 and np.linalg.norm(d_marker - d_pelvis) < 0.03
    # head markers are up, heel markers down
    assert P[0, names.index("LFHD"), 2] > 1.4 and P[0, names.index("LHEE"), 2] < 0.15


def _silhouette(cam, frame: int, verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Pixels whose centre the mesh covers, after projecting it with the camera's distortion.

    Vertices are projected to distorted pixels (u, v) and rasterized as the points (u z, v z, z)
    of an identity camera, so coverage is tested at pixel centres like a renderer does.
    """
    import torch

    from renderers.rasterize import rasterize

    uv, depth = cam.project(torch.as_tensor(verts, dtype=torch.float64), frame)
    pts = torch.cat([uv * depth[:, None], depth[:, None]], 1).float()
    eye = torch.eye(3)[None]
    fr = rasterize(pts[None], torch.as_tensor(faces), eye, eye, torch.zeros(1, 3),
                   torch.zeros(1, 2, dtype=torch.long), (cam.height, cam.width), cull_backfaces=False)
    return (fr.face_idx[0, 0] >= 0).numpy().astype(np.uint8) * 255


def test_projected_truth_lands_on_the_actor(take):
    """The gt mesh, projected with the written (distorted, moving) cameras, covers the actor mask."""
    from mocap.cameras import read_cameras_json

    cams = read_cameras_json(take / "cameras.json")
    m = np.load(take / "gt" / "motion.npz")
    ious = []
    for name, off in _offsets(take).items():
        for t in (0, T // 2, T - 1):
            v = t + off
            mask = cv2.imread(str(take / "gt" / "masks" / name / f"{v:06d}.png"), cv2.IMREAD_GRAYSCALE) > 127
            sil = _silhouette(cams[name], v, m["vertices"][t], m["faces"]) > 127
            assert mask.sum() > 300
            ious.append((mask & sil).sum() / (mask | sil).sum())
    assert min(ious) > 0.95, ious


def test_flash_frames_match_sync_offsets(take):
    from mocap.synth.video import read_frames

    onsets = {}
    for name, off in _offsets(take).items():
        lum = read_frames(take / "videos" / f"{name}.mp4").mean(axis=(1, 2, 3))
        base = np.median(lum)
        bright = np.nonzero(lum > base + 40)[0]
        assert len(bright) >= 2
        onsets[name] = int(bright[0])
        assert onsets[name] == off - FLASH_LEAD  # the flash is at timeline frame -FLASH_LEAD
    offs = _offsets(take)
    assert onsets["cam1"] - onsets["cam2"] == offs["cam1"] - offs["cam2"]


def test_cameras_follow_at_distance_and_separation(take):
    from mocap.cameras import read_cameras_json

    cams = read_cameras_json(take / "cameras.json")
    m = np.load(take / "gt" / "motion.npz")
    pelvis = m["joints"][:, 0]
    az = {}
    for name, off in _offsets(take).items():
        c = cams[name].center_at(np.arange(off, off + T)).numpy()
        d = np.linalg.norm((c - pelvis)[:, :2], axis=1)
        assert d.min() > 2.0 and d.max() < 6.6
        rel = c[:, :2] - pelvis[:, :2]
        az[name] = np.arctan2(rel[:, 1], rel[:, 0])
        assert 1.1 < c[:, 2].mean() < 1.9
        # the actor is in front of every camera
        R, tt = cams[name].pose_at(np.arange(off, off + T))
        z = (R.numpy() @ pelvis[..., None])[:, 2, 0] + tt.numpy()[:, 2]
        assert (z > 1.5).all()
    sep = np.degrees(np.abs(np.angle(np.exp(1j * (az["cam2"] - az["cam1"])))))
    assert np.all(np.abs(sep - 20) < 6), sep


def test_same_seed_same_files(take, tmp_path):
    """Two runs of ``mocap synth`` with one seed write byte-identical files (videos included),
    also when one run's stdout is a file and the other's a pipe (FFmpeg's own RGB -> YUV
    conversion gave different bytes then)."""
    out = tmp_path / "again"
    _synth(out, log=tmp_path / "stdout.txt")

    def digest(root: Path) -> dict:
        return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted(root.rglob("*")) if p.is_file()}

    a, b = digest(take), digest(out)
    assert a.keys() == b.keys() and len(a) > 50
    assert [k for k in a if a[k] != b[k]] == []


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--cameras", "4"], "--cameras must be 1, 2 or 3"),
        (["--separation", "45"], "5 to 30 degrees"),
        (["--motion", "no/such.bvh"], "not found"),
        (["--frames", "400", "--extend", "refuse"], "asks for 400"),
    ],
)
def test_bad_input_one_line_error(tmp_path, capsys, extra, message):
    base = ["synth", "--frames", "4", "--width", "64", "--height", "36", "--quiet", "--out", str(tmp_path / "t")]
    assert main(base + extra) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_unmappable_bvh_lists_expected_names(tmp_path, capsys):
    from mocap.motion import DEFAULT_MOTION

    text = DEFAULT_MOTION.read_text().replace("LeftForeArm", "lradius")
    bad = tmp_path / "bad.bvh"
    bad.write_text(text)
    assert main(["synth", "--motion", str(bad), "--frames", "4", "--quiet", "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err
    assert "lradius" in err and "expected names" in err and "LeftForeArm" in err


def test_suite_tiers():
    from mocap.synth.suite import load_suite, tier_configs

    suite = load_suite(Path(__file__).resolve().parents[1] / "experiments" / "benchmarks" / "handheld.yaml")
    small = tier_configs(suite, "small")
    assert small and all(c.frames <= 30 and (c.width, c.height) == (480, 270) for c in small)
    dev = tier_configs(suite, "dev")
    assert 2 <= len(dev) <= 3 and all(c.frames <= 100 for c in dev)
    full = tier_configs(suite, "full")
    assert len(full) >= 8 and len({c.seed for c in full}) == len(full)
    assert any(c.separation == 5 for c in full)
    assert any(c.cameras == 3 and c.light == "changing" and c.shadows for c in full)
    assert sum(c.cameras == 2 for c in full) > len(full) / 2


def test_suite_errors(tmp_path):
    from mocap.errors import ConfigError
    from mocap.synth.suite import load_suite

    p = tmp_path / "s.yaml"
    p.write_text("takes:\n  a: {motion: builtin, seeed: 1}\n")
    with pytest.raises(ConfigError, match="unknown key 'seeed'"):
        load_suite(p)


def test_rgb_to_yuv420p_round_trip():
    """Our BT.601 conversion decodes (through FFmpeg) back to the colours, blocks of 2x2 exactly
    to a couple of levels; a bad coefficient or plane order would be off by tens."""
    import av

    from mocap.synth.video import rgb_to_yuv420p

    rng = np.random.default_rng(3)
    img = np.repeat(np.repeat((rng.random((9, 12, 3)) * 255).astype(np.uint8), 2, 0), 2, 1)
    yuv = rgb_to_yuv420p(img)
    assert yuv.shape == (27, 24) and yuv.dtype == np.uint8
    back = av.VideoFrame.from_ndarray(yuv, format="yuv420p").to_ndarray(format="rgb24").astype(int)
    assert np.abs(back - img).max() <= 3
