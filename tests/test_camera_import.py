"""Calibration importers: COLMAP models, Qualisys .qca.txt (synthetic and the real Pose2Sim take),
and the dispatcher by file type."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from mocap.cameras import (
    CameraSet,
    calibration_kind,
    import_calibration,
    import_colmap,
    import_qualisys,
    project,
    triangulate_dlt,
    write_cameras_json,
)
from mocap.errors import CalibrationError

F64 = torch.float64
DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
POSE2SIM = DATA / "real" / "pose2sim-single"


def _rotation(seed: int) -> np.ndarray:
    return cv2.Rodrigues(np.random.default_rng(seed).normal(size=3))[0]


# ---------------------------------------------------------------------------------------------
# COLMAP
def _colmap_model(folder: Path, text: bool = False) -> dict:
    """A tiny reconstruction: camA (OPENCV, frames 0..2), camB (PINHOLE, frames 0 and 2 only)."""
    import pycolmap

    rec = pycolmap.Reconstruction()
    camA = pycolmap.Camera.create_from_model_name(1, "OPENCV", 500.0, 640, 480)
    camA.params = [510.0, 505.0, 322.0, 241.0, -0.1, 0.02, 1e-3, -2e-3]
    camB = pycolmap.Camera.create_from_model_name(2, "PINHOLE", 800.0, 1280, 720)
    camB.params = [800.0, 801.0, 640.0, 360.0]
    for cam in (camA, camB):
        rec.add_camera_with_trivial_rig(cam)
    poses = {}
    image_id = 1
    for cam_id, name, frames in ((1, "camA", (0, 1, 2)), (2, "camB", (0, 2))):
        for f in frames:
            R = _rotation(10 * cam_id + f)
            t = np.array([0.1 * f, -0.2, 3.0 + cam_id])
            img = pycolmap.Image(name=f"{name}/{f:06d}.png", camera_id=cam_id, image_id=image_id)
            rec.add_image_with_trivial_frame(img, pycolmap.Rigid3d(pycolmap.Rotation3d(R), t))
            poses[(name, f)] = (R, t)
            image_id += 1
    folder.mkdir(parents=True)
    (rec.write_text if text else rec.write_binary)(str(folder))
    if text:  # models from COLMAP < 3.12 have no rigs/frames files: they must read the same
        for legacy in ("rigs.txt", "frames.txt"):
            (folder / legacy).unlink(missing_ok=True)
    return poses


@pytest.mark.parametrize("text", [False, True], ids=["bin", "txt"])
def test_colmap_import_round_trips_K_R_t(tmp_path, text):
    poses = _colmap_model(tmp_path / "sparse" / "0", text=text)
    with pytest.warns(UserWarning, match="camB.*1 of 3 frames not registered"):
        rig = import_colmap(tmp_path, fps=25.0)  # finds sparse/0
    assert rig.names == ["camA", "camB"]
    a, b = rig["camA"], rig["camB"]
    assert (a.width, a.height, a.fps, a.num_frames) == (640, 480, 25.0, 3)
    # COLMAP's pixel centres sit at +0.5: OpenCV principal point = COLMAP's - 0.5
    np.testing.assert_allclose(a.K.numpy(), [[510, 0, 321.5], [0, 505, 240.5], [0, 0, 1]])
    np.testing.assert_allclose(a.dist.numpy(), [-0.1, 0.02, 1e-3, -2e-3, 0])
    np.testing.assert_allclose(b.K.numpy(), [[800, 0, 639.5], [0, 801, 359.5], [0, 0, 1]])
    for (name, f), (R, t) in poses.items():
        Ri, ti = rig[name].pose_at(f)
        np.testing.assert_allclose(Ri.numpy(), R, atol=1e-9)
        np.testing.assert_allclose(ti.numpy(), t, atol=1e-9)
    # camB frame 1 was not registered: halfway between its neighbours
    np.testing.assert_allclose(b.t[1].numpy(), (poses[("camB", 0)][1] + poses[("camB", 2)][1]) / 2)


def test_colmap_projection_agrees_with_pycolmap(tmp_path):
    import pycolmap

    _colmap_model(tmp_path / "m")
    rec = pycolmap.Reconstruction()
    rec.read(str(tmp_path / "m"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rig = import_colmap(tmp_path / "m")
    img = next(i for i in rec.images.values() if i.name == "camA/000001.png")
    X = np.array([[0.1, 0.2, 0.3], [-0.3, 0.1, 0.0]])
    ref = np.stack([img.project_point(x) for x in X]) - 0.5  # COLMAP -> OpenCV pixel convention
    cam = rig["camA"]
    R, t = cam.pose_at(1)
    uv, depth = project(torch.tensor(X), cam.K, R, t, cam.dist)
    np.testing.assert_allclose(uv.numpy(), ref, atol=1e-6)


def test_colmap_still_images_and_models(tmp_path):
    import pycolmap

    rec = pycolmap.Reconstruction()
    models = {"SIMPLE_PINHOLE": [700, 320, 240], "SIMPLE_RADIAL": [700, 320, 240, 0.05],
              "RADIAL": [700, 320, 240, 0.05, -0.01]}
    for i, (model, params) in enumerate(models.items(), start=1):
        cam = pycolmap.Camera.create_from_model_name(i, model, 700.0, 640, 480)
        cam.params = params
        rec.add_camera_with_trivial_rig(cam)
        img = pycolmap.Image(name=f"{model.lower()}.jpg", camera_id=i, image_id=i)
        rec.add_image_with_trivial_frame(img, pycolmap.Rigid3d(pycolmap.Rotation3d(_rotation(i)), np.ones(3)))
    rec.write_text(str(tmp_path))
    rig = import_colmap(tmp_path, scale=2.0)
    assert sorted(rig.names) == ["radial", "simple_pinhole", "simple_radial"]
    assert not any(c.is_moving for c in rig)
    np.testing.assert_allclose(rig["radial"].dist.numpy(), [0.05, -0.01, 0, 0, 0])
    np.testing.assert_allclose(rig["simple_radial"].dist.numpy(), [0.05, 0, 0, 0, 0])
    np.testing.assert_allclose(rig["simple_pinhole"].K.numpy(), [[700, 0, 319.5], [0, 700, 239.5], [0, 0, 1]])
    np.testing.assert_allclose(rig["radial"].t.numpy(), [2.0, 2.0, 2.0])  # scale applies to t


def test_colmap_errors(tmp_path):
    import pycolmap

    with pytest.raises(CalibrationError, match="no COLMAP model"):
        import_colmap(tmp_path)
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera.create_from_model_name(1, "OPENCV_FISHEYE", 500.0, 640, 480)
    rec.add_camera_with_trivial_rig(cam)
    rec.add_image_with_trivial_frame(pycolmap.Image(name="a.jpg", camera_id=1, image_id=1), pycolmap.Rigid3d())
    rec.write_binary(str(tmp_path))
    with pytest.raises(CalibrationError, match="OPENCV_FISHEYE is not supported"):
        import_colmap(tmp_path)
    (tmp_path / "cameras.bin").write_bytes(b"garbage")
    with pytest.raises(CalibrationError, match="cannot read the COLMAP model"):
        import_colmap(tmp_path)


# ---------------------------------------------------------------------------------------------
# Qualisys, synthetic
def _qca_camera(name, K, dist, R, t, window=(0, 0, 1087, 1919)) -> str:
    """XML of one camera, written with the format's conventions from an OpenCV camera."""
    left, top, right, bottom = window
    N = np.diag([1.0, -1.0, -1.0]) @ R  # Qualisys axes; Q = N^T is camera-to-world, by columns
    centre = -R.T @ t * 1000.0
    r = " ".join(f'r{i + 1}{j + 1}="{float(N[i, j])!r}"' for i in range(3) for j in range(3))
    fov = f'left="{left}" top="{top}" right="{right}" bottom="{bottom}"'
    return (
        f'<camera active="1" serial="{name}" viewrotation="0"><fov_video {fov}/>'
        f'<transform x="{float(centre[0])!r}" y="{float(centre[1])!r}" z="{float(centre[2])!r}" {r}/>'
        f'<intrinsic focallength="9.3" focalLengthU="{float(K[0, 0] * 64)!r}" focalLengthV="{float(K[1, 1] * 64)!r}" '
        f'centerPointU="{float((K[0, 2] + left) * 64)!r}" centerPointV="{float((K[1, 2] + top) * 64)!r}" skew="0" '
        f'radialDistortion1="{float(dist[0])!r}" radialDistortion2="{float(dist[1])!r}" '
        f'radialDistortion3="{float(dist[4])!r}" '
        f'tangentalDistortion1="{float(dist[2])!r}" tangentalDistortion2="{float(dist[3])!r}"/></camera>'
    )


def _qca(tmp_path, cameras_xml, name="calib.qca.txt") -> Path:
    path = tmp_path / name
    path.write_text(f'<?xml version="1.0"?><calibration><cameras>{"".join(cameras_xml)}</cameras></calibration>')
    return path


def test_qualisys_synthetic_round_trip(tmp_path):
    K = np.array([[1500.0, 0, 500.0], [0, 1490.0, 900.0], [0, 0, 1]])
    dist = np.array([-0.05, 0.1, 1e-3, -1e-3, 0.0])
    R, t = _rotation(1), np.array([0.2, -0.1, 3.5])
    path = _qca(tmp_path, [_qca_camera("c1", K, dist, R, t, window=(8, 4, 1095, 1923))])
    rig = import_qualisys(path, fps=50.0)
    cam = rig["c1"]
    assert (cam.width, cam.height, cam.fps) == (1088, 1920, 50.0)
    np.testing.assert_allclose(cam.K.numpy(), K, atol=1e-9)
    np.testing.assert_allclose(cam.dist.numpy(), dist)
    np.testing.assert_allclose(cam.R.numpy(), R, atol=1e-12)
    np.testing.assert_allclose(cam.t.numpy(), t, atol=1e-12)
    # a half-size video: intrinsics scaled; a video a few pixels narrower: principal point kept
    half = import_qualisys(path, video_sizes={"c1": (544, 960)})["c1"]
    np.testing.assert_allclose(half.K[0, 0].item(), 750.0)
    with pytest.warns(UserWarning, match="keeping the principal point"):
        narrow = import_qualisys(path, video_sizes={"c1": (1080, 1920)})["c1"]
    assert narrow.width == 1080 and torch.equal(narrow.K, cam.K)
    with pytest.raises(CalibrationError, match="'c1'.*video size 700x1920"):
        import_qualisys(path, video_sizes={"c1": (700, 1920)})


def test_qualisys_errors(tmp_path):
    with pytest.raises(CalibrationError, match="not found"):
        import_qualisys(tmp_path / "none.qca.txt")
    bad = tmp_path / "bad.qca.txt"
    bad.write_text("<calibration><cameras>")
    with pytest.raises(CalibrationError, match="not a readable Qualisys XML"):
        import_qualisys(bad)
    xml = _qca_camera("c1", np.diag([1500.0, 1500, 1]), np.zeros(5), np.eye(3), np.ones(3))
    with pytest.raises(CalibrationError, match="camera 'c1': missing attribute 'intrinsic.focalLengthV'"):
        import_qualisys(_qca(tmp_path, [xml.replace("focalLengthV", "focalLengthW")]))
    with pytest.raises(CalibrationError, match="camera 'c1'.*'K'.*non-positive focal"):
        import_qualisys(_qca(tmp_path, [xml.replace('focalLengthU="', 'focalLengthU="-')]))


# ---------------------------------------------------------------------------------------------
# Qualisys, the real Pose2Sim take: four fixed portrait cameras, a person on a treadmill
# Centre of the person's head in frame 0 of each video, found once by fitting a circle to the upper
# outline of the cyan swim cap (HSV threshold, hue 80..100), checked by eye on crops of the frames.
HEAD_PX = {"cam01": (485.6, 368.6), "cam02": (536.0, 433.1), "cam03": (612.2, 467.6), "cam04": (256.4, 532.3)}


@pytest.fixture(scope="module")
def pose2sim_rig() -> CameraSet:
    if not (POSE2SIM / "Calib.qca.txt").is_file():
        pytest.skip(f"real data not found at {POSE2SIM}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rig = import_calibration(POSE2SIM / "Calib.qca.txt")  # reads sizes/fps of the cam0N.mp4 beside it
    # the file says 1088 px wide for all; cam01/cam02's videos are 1080 wide
    assert sum("keeping the principal point" in str(w.message) for w in caught) == 2
    return rig


def test_qualisys_real_import_sizes(pose2sim_rig):
    rig = pose2sim_rig
    assert rig.names == ["cam01", "cam02", "cam03", "cam04"]
    assert [(c.width, c.height) for c in rig] == [(1080, 1920), (1080, 1920), (1088, 1920), (1088, 1920)]
    assert all(c.fps == 60.0 for c in rig)
    f = rig["cam01"].K[0, 0].item()
    assert abs(f - 107599.671875 / 64) < 1e-9 and abs(rig["cam01"].K[0, 2].item() - 34110.316406 / 64) < 1e-9
    # all four cameras stand around the capture volume about 1.7..2.1 m above the floor
    heights = [c.center_at(0)[2].item() for c in rig]
    assert all(1.5 < z < 2.3 for z in heights)


def test_qualisys_real_head_triangulates_and_reprojects(pose2sim_rig):
    rig = pose2sim_rig
    # the hand-picked pixels are on the cyan cap in frame 0 of each video
    for name, (u, v) in HEAD_PX.items():
        cap = cv2.VideoCapture(str(POSE2SIM / f"{name}.mp4"))
        ok, frame = cap.read()
        cap.release()
        assert ok and frame.shape[:2] == (rig[name].height, rig[name].width)
        patch = frame[int(v) - 2:int(v) + 3, int(u) - 2:int(u) + 3]
        hue, sat, _ = cv2.cvtColor(patch, cv2.COLOR_BGR2HSV).reshape(-1, 3).mean(0)
        assert 80 <= hue <= 100 and sat > 120, name

    K, R, t = rig.stack(0, dtype=F64)
    dist = rig.distortion(F64)
    uv = torch.tensor([HEAD_PX[n] for n in rig.names], dtype=F64)[:, None]  # (C, 1, 2)
    # triangulate from cam03 + cam04 and reproject into cam01 + cam02
    X = triangulate_dlt(uv[2:], K[2:], R[2:], t[2:], dist[2:])  # (1, 3)
    uv_hat, depth = project(X[None], K, R, t, dist)  # (C, 1, 2), (C, 1)
    err = (uv_hat - uv).norm(dim=-1).squeeze(1)
    assert bool((depth > 0).all()), depth
    assert err[2:].max() < 15.0  # the two views used: their rays pass ~1.5 cm apart (8.2, 8.7 px)
    assert err[:2].max() < 30.0, err  # measured 18.0 px (cam01) and 5.0 px (cam02)
    assert 1.4 < X[0, 2].item() < 2.0, X  # head centre height above the floor; measured 1.64 m
    # all four views together fit the head within a few head radii (~50 px)
    X4 = triangulate_dlt(uv, K, R, t, dist)
    err4 = (project(X4[None], K, R, t, dist)[0] - uv).norm(dim=-1)
    assert err4.max() < 20.0, err4


# ---------------------------------------------------------------------------------------------
# dispatcher
def test_import_calibration_dispatches_by_type(tmp_path):
    _colmap_model(tmp_path / "colmap" / "sparse" / "0")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rig = import_calibration(tmp_path / "colmap")
        assert rig.names == ["camA", "camB"] and calibration_kind(tmp_path / "colmap") == "colmap"
        assert import_calibration(tmp_path / "colmap" / "sparse" / "0" / "cameras.bin").names == rig.names
    write_cameras_json(tmp_path / "take" / "cameras.json", rig)
    assert import_calibration(tmp_path / "take").names == rig.names  # a take folder
    assert import_calibration(tmp_path / "take" / "cameras.json")["camA"].num_frames == 3
    qca = _qca(tmp_path, [_qca_camera("q", np.diag([900.0, 900, 1]), np.zeros(5), np.eye(3), np.ones(3))], "x.xml")
    assert calibration_kind(qca) == "qualisys"  # told by content
    assert import_calibration(qca).names == ["q"]
    other = tmp_path / "notes.txt"
    other.write_text("hello")
    with pytest.raises(CalibrationError, match="unknown calibration format"):
        import_calibration(other)
    with pytest.raises(CalibrationError, match="not found"):
        import_calibration(tmp_path / "missing.json")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CalibrationError, match="no COLMAP model and no cameras.json"):
        import_calibration(tmp_path / "empty")
    (tmp_path / "j.json").write_text(json.dumps({"cameras": {}}))
    with pytest.raises(CalibrationError, match="non-empty"):
        import_calibration(tmp_path / "j.json")
