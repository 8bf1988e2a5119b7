"""``mocap calibrate``: SfM calibration of a small synthetic take against its true cameras,
``--import`` round trips, the world-frame helpers and the error paths (one line, exit 2)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from mocap.calibrate.benchmark import _actor_distance, _true_height, compare_calibrations, umeyama
from mocap.calibrate.frames import sample_indices
from mocap.calibrate.masks import mediapipe_available
from mocap.calibrate.world import build_world, centres, ground_plane, parse_scale_distance
from mocap.cameras import read_cameras_json, write_cameras_json
from mocap.cli import main
from mocap.errors import CalibrationError, InputError

# Measured on this take (2 cameras 15 deg apart, 20 timeline frames at 320x180, 10 sampled frames
# per video, MediaPipe masks, global mapper): orientation-aligned rotation 0.30 deg, relative
# rotation 0.34 deg, aligned centres 0.16 % (max 1.15 %) of the camera-to-actor distance, up
# 2.2 deg, scale -2.9 %. The 40- to 60-frame takes of benchmarks/results/calibrate.json do better.
BOUNDS = {"orient_rot_deg": 1.0, "relative_rot_deg": 1.0, "pos_pct_mean": 0.8, "pos_pct_max": 3.0,
          "up_deg": 6.0, "scale_pct": 10.0}


def _err_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.fixture(scope="module")
def synth_take(tmp_path_factory) -> Path:
    from mocap.synth.take import SynthConfig, synthesize

    out = tmp_path_factory.mktemp("caltake") / "small"
    synthesize(SynthConfig(motion="builtin", cameras=2, frames=20, seed=3, width=320, height=180, max_offset=4,
                           name="small"), out, progress=False)
    return out


@pytest.fixture(scope="module")
def calibrated(synth_take, tmp_path_factory):
    """(take copy without cameras.json, its work folder, the truth) after `mocap calibrate`."""
    base = tmp_path_factory.mktemp("calrun")
    copy = base / "take"
    (copy).mkdir()
    shutil.copytree(synth_take / "videos", copy / "videos")
    truth = read_cameras_json(synth_take / "cameras.json")
    args = ["calibrate", str(copy), "--max-frames", "10", "--width", "320", "--quiet", "--work", str(base / "work")]
    if mediapipe_available():
        args += ["--actor-height", f"{_true_height(synth_take):.4f}"]
    else:  # no segmenter: the motion mask, and the scale from the true distance of two centres
        d = float(np.linalg.norm(truth["cam1"].center_at(0) - truth["cam2"].center_at(0)))
        args += ["--scale-distance", f"cam1:0,cam2:0={d:.5f}"]
    assert main(args) == 0
    return copy, base / "work", truth


def test_calibrated_take_matches_truth(calibrated, synth_take):
    copy, _, truth = calibrated
    est = read_cameras_json(copy / "cameras.json")
    assert est.names == truth.names
    for cam in est:
        cap = cv2.VideoCapture(str(copy / "videos" / f"{cam.name}.mp4"))
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        cap.release()
        assert cam.is_moving and cam.num_frames == n  # every video frame has a pose
        assert (cam.width, cam.height) == (truth[cam.name].width, truth[cam.name].height)
    fig = compare_calibrations(est, truth, _actor_distance(synth_take, truth))
    assert fig["rotation_deg_orient_aligned"]["mean"] < BOUNDS["orient_rot_deg"], fig
    assert fig["relative_rotation_deg"]["mean"] < BOUNDS["relative_rot_deg"], fig
    assert fig["position_pct"]["mean"] < BOUNDS["pos_pct_mean"], fig
    assert fig["position_pct"]["max"] < BOUNDS["pos_pct_max"], fig
    assert fig["world"]["up_error_deg"]["mean"] < BOUNDS["up_deg"], fig
    assert abs(fig["world"]["scale_error_pct"]) < BOUNDS["scale_pct"], fig
    # the world: cameras above the ground at a handheld height, the actor near the origin
    for cam in est:
        h = cam.center_at(np.arange(cam.num_frames))[:, 2]
        assert (h > 0.8).all() and (h < 2.5).all()
    report = json.loads((copy / "calibration_report.json").read_text())
    for name, c in report["cameras"].items():
        assert len(c["frame_status"]) == est[name].num_frames
        assert set(c["frame_status"]) <= {"sfm", "pnp", "interpolated"}
        assert c["registration"]["sfm"] >= 5 and c["registration"]["pnp"] >= 5


def test_calibrated_take_opens(calibrated):
    from mocap.take import Take

    take = Take.open(calibrated[0])
    assert take.num_frames >= 20 - 4 and take.cameras["cam1"].is_moving
    take.close()


def test_existing_cameras_json_needs_force(calibrated, capsys):
    copy = calibrated[0]
    assert main(["calibrate", str(copy), "--quiet"]) == 2
    assert "--force" in _err_line(capsys)


def test_import_round_trips(calibrated, tmp_path, capsys):
    copy, work, truth = calibrated
    take = tmp_path / "take"
    shutil.copytree(copy / "videos", take / "videos")
    # cameras.json -> cameras.json: the same rig
    assert main(["calibrate", str(take), "--import", str(copy / "cameras.json")]) == 0
    a, b = read_cameras_json(copy / "cameras.json"), read_cameras_json(take / "cameras.json")
    for ca in a:
        cb = b[ca.name]
        assert np.allclose(ca.K, cb.K) and np.allclose(ca.R, cb.R, atol=1e-9) and np.allclose(ca.t, cb.t, atol=1e-9)
    # the COLMAP model of the calibration (--work): sampled frames registered, the others interpolated
    assert main(["calibrate", str(take), "--import", str(work / "sparse" / "best"), "--force"]) == 0
    c = read_cameras_json(take / "cameras.json")
    assert c.names == truth.names and all(cam.is_moving for cam in c)
    assert c["cam1"].fps == pytest.approx(truth["cam1"].fps)
    fig = compare_calibrations(c, truth, 3.5)  # COLMAP's world: compare after the alignment
    assert fig["rotation_deg_orient_aligned"]["mean"] < 2.0


# ---------------------------------------------------------------------------------------------
# error paths
@pytest.fixture()
def video_take(tmp_path) -> Path:
    """A take with one short 64x48 video 'cam1' (no calibration)."""
    take = tmp_path / "vt"
    (take / "videos").mkdir(parents=True)
    wr = cv2.VideoWriter(str(take / "videos" / "cam1.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (64, 48))
    rng = np.random.default_rng(0)
    for _ in range(5):
        wr.write(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    wr.release()
    return take


def _cameras_dict(width=64, height=48, K=None, name="cam1") -> dict:
    K = K or [[50.0, 0, 32.0], [0, 50.0, 24.0], [0, 0, 1]]
    return {"units": "m", "cameras": {name: {"width": width, "height": height, "fps": 30.0, "K": K,
                                             "dist": [0, 0, 0, 0, 0], "R": np.eye(3).tolist(), "t": [0, 0, 3]}}}


@pytest.mark.parametrize("case, message", [
    ("missing", "not found"),
    ("nan", "NaN"),
    ("singular", "singular"),
    ("wrong_name", "no camera named 'cam1'"),
    ("wrong_size", "its video is 64x48"),
    ("bad_json", "not valid JSON"),
])
def test_import_errors(video_take, tmp_path, capsys, case, message):
    src = tmp_path / "calib.json"
    if case == "nan":
        text = json.dumps(_cameras_dict()).replace("50.0", "NaN", 1)
        src.write_text(text)
    elif case == "singular":
        src.write_text(json.dumps(_cameras_dict(K=[[0.0, 0, 32.0], [0, 0.0, 24.0], [0, 0, 1]])))
    elif case == "wrong_name":
        src.write_text(json.dumps(_cameras_dict(name="other")))
    elif case == "wrong_size":
        src.write_text(json.dumps(_cameras_dict(width=640, height=480)))
    elif case == "bad_json":
        src.write_text("{not json")
    assert main(["calibrate", str(video_take), "--import", str(src)]) == 2
    line = _err_line(capsys)
    assert message in line, line
    assert not (video_take / "cameras.json").exists()


def test_import_good_file(video_take, tmp_path, capsys):
    src = tmp_path / "calib.json"
    src.write_text(json.dumps(_cameras_dict()))
    assert main(["calibrate", str(video_take), "--import", str(src)]) == 0
    assert read_cameras_json(video_take / "cameras.json")["cam1"].K[0, 0] == 50.0


@pytest.mark.parametrize("args, message", [
    (["--scale-distance", "cam1-0=2"], "--scale-distance must look like"),
    (["--scale-distance", "cam1:0,camX:0=2"], "no camera 'camX'"),
    (["--scale-distance", "cam1:0,cam1:9=2"], "has no video frame 9"),
    (["--actor-height", "170"], "--actor-height must be in metres"),
    (["--camera-model", "FISHEYE"], "--camera-model must be one of"),
    (["--max-frames", "1"], "--max-frames must be >= 2"),
    (["--cameras", "nope"], "camera 'nope' not in take"),
])
def test_calibrate_option_errors(video_take, capsys, args, message):
    assert main(["calibrate", str(video_take), "--quiet", *args]) == 2
    assert message in _err_line(capsys)


def test_calibrate_bad_take(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "nothing")]) == 2
    assert "take folder not found" in _err_line(capsys)
    (tmp_path / "empty").mkdir()
    assert main(["calibrate", str(tmp_path / "empty"), "--quiet"]) == 2
    assert "no videos" in _err_line(capsys)


def test_calibrate_textureless_video_fails_cleanly(video_take, capsys):
    # five frames of noise: nothing to reconstruct -> one line, exit 2 (not a traceback)
    rc = main(["calibrate", str(video_take), "--quiet", "--mask", "none", "--scale-distance", "cam1:0,cam1:4=1"])
    assert rc == 2
    _err_line(capsys)


# ---------------------------------------------------------------------------------------------
# helpers
def test_sample_indices_skip_flash_and_cover_video():
    s = sample_indices(100, None, 10)
    assert len(s) <= 11 and s[0] == 0 and s[-1] >= 90
    s = sample_indices(30, 5, 99, excluded={5, 10})
    assert 5 not in s and 10 not in s and len(s) == 7 and s[-1] == 29  # the long tail adds the last frame


def test_ground_plane_ignores_walls():
    rng = np.random.default_rng(1)
    ground = np.c_[rng.uniform(-5, 5, (400, 2)), rng.normal(0, 0.01, 400)]
    wall = np.c_[rng.uniform(-5, 5, 600), np.full(600, 6.0), rng.uniform(0, 4, 600)]  # more wall than ground
    pts = np.concatenate([ground, wall])
    tilt = cv2.Rodrigues(np.array([0.1, -0.05, 0.3]))[0]
    pts = pts @ tilt.T
    cams = np.array([[0.0, -3.0, 1.5], [1.0, -3.0, 1.5]]) @ tilt.T
    up_prior = tilt @ cv2.Rodrigues(np.array([0.15, 0.0, 0.0]))[0] @ [0, 0, 1.0]  # 9 deg off
    n, d, inl = ground_plane(pts, up_prior, cams, threshold=0.05)
    assert np.degrees(np.arccos(n @ (tilt @ [0, 0, 1.0]))) < 0.5
    assert inl[:400].mean() > 0.95 and inl[400:].mean() < 0.05


def test_build_world_scale_distance_and_axes():
    rng = np.random.default_rng(2)
    R = np.stack([cv2.Rodrigues(np.array([-1.7, 0.0, 0.1 * i]))[0] for i in range(4)])
    C = np.array([[0.0, -3.0, 0.5], [0.5, -3.0, 0.5], [1.0, -3.0, 0.5], [1.5, -3.0, 0.5]])
    t = -np.einsum("fij,fj->fi", R, C)
    pts = np.c_[rng.uniform(-3, 3, (50, 2)), np.full(50, -1.0)]
    sim = build_world(pts, R, t, heights=None, feet=None, actor_height=None,
                      scale_pair=(C[0], C[3], 3.0), plane=(np.array([0.0, 0.0, 1.0]), 1.0))
    Rn, tn = sim.apply_poses(R, t)
    Cn = centres(Rn, tn)
    assert np.linalg.norm(Cn[0] - Cn[3]) == pytest.approx(3.0)
    assert np.allclose(Cn[:, 2], 3.0)  # 1.5 units above the plane z = -1, scale 2
    assert np.allclose(sim.apply_points(pts)[:, 2], 0.0, atol=1e-9)
    with pytest.raises(CalibrationError, match="actor's height"):
        build_world(pts, R, t, heights=np.array([1.0]), feet=None, actor_height=1.7, scale_pair=None,
                    plane=(np.array([0.0, 0.0, 1.0]), 1.0))
    with pytest.raises(InputError):
        parse_scale_distance("cam1:0,cam2:0=-1")


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(30, 3))
    Q = cv2.Rodrigues(np.array([0.3, -0.2, 0.9]))[0]
    dst = 2.5 * src @ Q.T + [1.0, 2.0, 3.0]
    Qe, s, o = umeyama(src, dst)
    assert np.allclose(Qe, Q) and s == pytest.approx(2.5) and np.allclose(o, [1, 2, 3])


def test_compare_identical_is_zero(tmp_path):
    d = _cameras_dict()
    d["cameras"]["cam2"] = dict(d["cameras"]["cam1"], t=[1.0, 0.0, 3.0])
    d["cameras"]["cam3"] = dict(d["cameras"]["cam1"], t=[0.0, 1.0, 2.0],
                                R=cv2.Rodrigues(np.array([0.0, 0.3, 0.0]))[0].tolist())
    p = tmp_path / "c.json"
    p.write_text(json.dumps(d))
    rig = read_cameras_json(p)
    fig = compare_calibrations(rig, rig, 3.5)
    assert fig["rotation_deg"]["max"] < 1e-5 and fig["position_cm"]["max"] < 1e-6
    write_cameras_json(tmp_path / "d.json", rig)


def test_motion_mask_finds_part_of_the_walker(synth_take):
    from mocap.calibrate.frames import read_video
    from mocap.calibrate.masks import motion_mask

    v = read_video("cam1", synth_take / "videos" / "cam1.mp4", 320, None, 6, progress=False)
    recall, false = [], []
    for i in v.sampled[1:-1]:
        m = motion_mask(v, i)
        gt = cv2.imread(str(synth_take / "gt" / "masks" / "cam1" / f"{i:06d}.png"), 0) > 0
        recall.append((m & gt).sum() / max(1, gt.sum()))
        false.append((m & ~gt).sum() / (~gt).sum())
    assert np.mean(recall) > 0.1 and np.mean(false) < 0.05, (recall, false)
