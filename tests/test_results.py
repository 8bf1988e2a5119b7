"""Result folder: motion.npz round trip, timing.json, motion.bvh, overlays, checkpoints."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import av
import numpy as np
import pytest
import torch
import trimesh

from mocap.body import COCO17_NAMES, DOF_NAMES, JOINT_NAMES
from mocap.cameras import Camera, CameraSet
from mocap.errors import ConfigError, InputError
from mocap.results import (
    MOTION_KEYS,
    Checkpoint,
    TrackerState,
    config_hash,
    joint_parents,
    load_checkpoint,
    read_motion_npz,
    save_npz_atomic,
    write_motion_bvh,
    write_motion_npz,
    write_overlays,
    write_timing,
)
from mocap.results.overlays import face_ids_painter, rasterizer


def _poses(T, seed=0):
    g = torch.Generator().manual_seed(seed)
    p = torch.zeros(T, 39)
    p[:, :3] = torch.randn(T, 3, generator=g) * 0.1
    p[:, 3:] = torch.randn(T, 36, generator=g) * 0.2
    return p


# ----------------------------------------------------------------------------- motion.npz
def test_motion_npz_round_trip(tmp_path, body):
    T = 5
    poses = _poses(T)
    unc = torch.rand(T, 39)
    path = write_motion_npz(tmp_path / "motion.npz", body, poses, np.arange(10, 15), unc, chunk=2,
                            extra={"energy": np.arange(T, dtype=np.float32)})
    with np.load(path, allow_pickle=False) as raw:
        assert set(raw.files) == set(MOTION_KEYS) | {"energy"}
    m = read_motion_npz(path)
    V, F, J = body.num_vertices, body.faces.shape[0], len(JOINT_NAMES)
    assert m.pose.shape == (T, 39) and m.pose.dtype == np.float32
    assert m.dof_names == list(DOF_NAMES) and m.joint_names == list(JOINT_NAMES)
    assert m.frame_index.tolist() == list(range(10, 15))
    assert m.joints.shape == (T, J, 3) and m.keypoints_coco17.shape == (T, 17, 3)
    assert m.vertices.shape == (T, V, 3) and m.vertices.dtype == np.float32
    assert m.faces.shape == (F, 3) and m.uncertainty.shape == (T, 39)
    assert m.shape == {"phenotype": body.phenotype}
    np.testing.assert_array_equal(m.extra["energy"], np.arange(T))
    out = body(poses)
    np.testing.assert_allclose(m.vertices, out.vertices.numpy(), atol=1e-6)
    np.testing.assert_allclose(m.keypoints_coco17, out.keypoints.numpy(), atol=1e-6)
    np.testing.assert_allclose(m.uncertainty, unc.numpy())
    assert len(COCO17_NAMES) == m.keypoints_coco17.shape[1]

    half = write_motion_npz(tmp_path / "half.npz", body, poses, np.arange(T), vertices_dtype=np.float16)
    mh = read_motion_npz(half)
    assert mh.vertices.dtype == np.float16 and np.abs(mh.vertices - m.vertices).max() < 2e-3
    assert (mh.uncertainty == 0).all()


def test_motion_npz_validation(tmp_path, body):
    with pytest.raises(InputError, match="poses must have shape"):
        write_motion_npz(tmp_path / "m.npz", body, torch.zeros(3, 38), np.arange(3))
    with pytest.raises(InputError, match="frame_index"):
        write_motion_npz(tmp_path / "m.npz", body, torch.zeros(3, 39), np.arange(4))
    with pytest.raises(InputError, match="clash"):
        write_motion_npz(tmp_path / "m.npz", body, torch.zeros(3, 39), np.arange(3), extra={"pose": 1})
    path = write_motion_npz(tmp_path / "m.npz", body, torch.zeros(3, 39), np.arange(3))
    with np.load(path) as d:
        arrays = dict(d)
    save_npz_atomic(tmp_path / "missing.npz", {k: v for k, v in arrays.items() if k not in ("faces", "shape")})
    with pytest.raises(InputError, match="missing keys faces, shape"):
        read_motion_npz(tmp_path / "missing.npz")
    save_npz_atomic(tmp_path / "bad.npz", {**arrays, "keypoints_coco17": arrays["keypoints_coco17"][:, :16]})
    with pytest.raises(InputError, match="keypoints_coco17"):
        read_motion_npz(tmp_path / "bad.npz")
    with pytest.raises(InputError, match="no such"):
        read_motion_npz(tmp_path / "nothing.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(InputError, match="not a readable"):
        read_motion_npz(tmp_path / "junk.npz")


# ----------------------------------------------------------------------------- timing.json
def test_write_timing(tmp_path):
    path = write_timing(tmp_path / "timing.json", 4, {"render": 2.0, "optimize": 6.0}, "cpu")
    t = json.loads(path.read_text())
    assert t == {"frames": 4, "seconds_per_frame": {"total": 2.0, "render": 0.5, "optimize": 1.5}, "device": "cpu"}
    t = json.loads(write_timing(tmp_path / "t2.json", 2, {"total": 10.0, "render": 2.0}, "cuda:0").read_text())
    assert t["seconds_per_frame"] == {"total": 5.0, "render": 1.0}
    with pytest.raises(InputError):
        write_timing(tmp_path / "t3.json", 0, {}, "cpu")


# ----------------------------------------------------------------------------- motion.bvh
def test_motion_bvh_reproduces_the_model_joints(tmp_path, body):
    from mocap.motion import read_bvh, read_pose_bvh_joints

    poses = _poses(4, seed=1)
    path = write_motion_bvh(tmp_path / "motion.bvh", body, poses, fps=30.0)
    bvh = read_bvh(path)
    assert bvh.num_frames == 4 and bvh.fps == pytest.approx(30.0, rel=1e-5)
    np.testing.assert_allclose(read_pose_bvh_joints(path), body(poses).joints.double().numpy(), atol=1e-4)


# ----------------------------------------------------------------------------- overlays
def _camera(name="cam0", dist=(0.05, -0.01, 0.0, 0.0, 0.0)):
    # at (0, -3, 1) looking along +y (world z up -> camera y down)
    R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    C = np.array([0.0, -3.0, 1.0])
    K = np.array([[120.0, 0, 47.5], [0, 120.0, 31.5], [0, 0, 1]])
    return Camera(name, 96, 64, 25.0, K, np.array(dist), R, -R @ C)


def _make_video(path, n=8, w=96, h=64):
    with av.open(str(path), mode="w") as c:
        s = c.add_stream("libx264", rate=25)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        for i in range(n):
            img = np.full((h, w, 3), 30 + 25 * i, np.uint8)
            for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                c.mux(p)
        for p in s.encode(None):
            c.mux(p)


def _sphere_motion(T):
    s = trimesh.creation.icosphere(subdivisions=2, radius=0.35)
    v = np.asarray(s.vertices)
    verts = np.stack([v + [0.05 * t - 0.15, 0.0, 1.0] for t in range(T)])
    joints = np.zeros((T, len(JOINT_NAMES), 3)) + [0.0, -0.4, 1.0]
    joints[:, :, 2] += np.linspace(-0.3, 0.3, len(JOINT_NAMES))
    return verts, np.asarray(s.faces), joints


def _read_back(path):
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        codec = s.codec_context.name
        frames = [f.to_ndarray(format="bgr24") for f in c.decode(s)]
    return codec, frames


def test_overlays_write_h264_with_the_right_frames(tmp_path):
    take = tmp_path / "take"
    (take / "videos").mkdir(parents=True)
    _make_video(take / "videos" / "cam0.mp4")
    (take / "sync.json").write_text(json.dumps({"offsets": {"cam0": 1}}))
    T = 6
    verts, faces, joints = _sphere_motion(T)
    out = tmp_path / "out"
    written = write_overlays(out, take, CameraSet([_camera()]), verts.astype(np.float16), faces, joints,
                             np.arange(1, 1 + T), png_frames=2, renderer="painter", progress=False)
    assert written == {"cam0": out / "overlays" / "cam0.mp4"}
    codec, frames = _read_back(written["cam0"])
    assert codec == "h264" and len(frames) == T and frames[0].shape == (64, 96, 3)
    # row k is timeline frame 1 + k = video frame 2 + k (grey 30 + 25 * frame) ...
    greys = [int(f[2, 2].mean()) for f in frames]
    assert [int(np.argmin(np.abs(30 + 25 * np.arange(8) - g))) for g in greys] == list(range(2, 8))
    # ... with the sphere over the centre
    assert np.abs(frames[0][32, 48].astype(int) - greys[0]).max() > 25
    assert sorted(p.name for p in (out / "overlays" / "cam0").iterdir()) == ["000001.png", "000006.png"]
    assert not list((out / "overlays").glob("*.tmp"))


def test_overlays_of_an_opened_take(tmp_path):
    from mocap.cameras import write_cameras_json
    from mocap.results import write_take_overlays
    from mocap.take import Take

    take_dir = tmp_path / "take"
    (take_dir / "videos").mkdir(parents=True)
    _make_video(take_dir / "videos" / "cam0.mp4")
    write_cameras_json(take_dir / "cameras.json", CameraSet([_camera()]))
    (take_dir / "sync.json").write_text(json.dumps({"offsets": {"cam0": 3}}))
    verts, faces, joints = _sphere_motion(2)
    take = Take.open(take_dir, init="none")
    try:
        written = write_take_overlays(tmp_path / "out", take, verts, faces, joints, [0, 1], progress=False)
    finally:
        take.close()
    greys = [int(f[2, 2].mean()) for f in _read_back(written["cam0"])[1]]
    assert [int(np.argmin(np.abs(30 + 25 * np.arange(8) - g))) for g in greys] == [3, 4]


def test_overlays_name_a_short_video_or_missing_one(tmp_path):
    take = tmp_path / "take"
    (take / "videos").mkdir(parents=True)
    _make_video(take / "videos" / "cam0.mp4", n=4)
    verts, faces, joints = _sphere_motion(3)
    cams = CameraSet([_camera()])
    with pytest.raises(InputError, match="ends before video frame 4"):
        write_overlays(tmp_path / "out", take, cams, verts, faces, joints, [0, 1, 2], {"cam0": 2}, progress=False)
    assert not (tmp_path / "out" / "overlays" / "cam0.mp4").exists()
    with pytest.raises(InputError, match="no video for camera 'cam1'"):
        write_overlays(tmp_path / "out", take, CameraSet([_camera("cam1")]), verts, faces, joints, [0, 1, 2],
                       progress=False)


def test_painter_fills_the_projected_triangle():
    uv = np.array([[10.0, 10.0], [50.0, 10.0], [10.0, 40.0], [12, 12], [30, 12], [12, 30]])
    depth = np.array([2.0, 2.0, 2.0, 1.0, 1.0, 1.0])
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    ids = face_ids_painter(uv, depth, faces, np.array([True, True]), (64, 96))
    assert ids[15, 15] == 1 and ids[35, 12] == 0 and ids[50, 50] == -1  # near face drawn last
    assert abs((ids >= 0).sum() - 0.5 * 40 * 30) < 0.15 * 600  # edge pixels included


@pytest.mark.skipif(rasterizer() is None, reason="renderers.rasterize not installed yet")
def test_raster_and_painter_overlays_agree(tmp_path):
    take = tmp_path / "take"
    (take / "videos").mkdir(parents=True)
    _make_video(take / "videos" / "cam0.mp4", n=2)
    verts, faces, joints = _sphere_motion(2)
    cams = CameraSet([_camera()])
    a = write_overlays(tmp_path / "a", take, cams, verts, faces, joints, [0, 1], renderer="painter", progress=False)
    b = write_overlays(tmp_path / "b", take, cams, verts, faces, joints, [0, 1], renderer="raster", progress=False)
    fa, fb = _read_back(a["cam0"])[1], _read_back(b["cam0"])[1]
    diff = np.abs(fa[0].astype(int) - fb[0].astype(int)).max(-1)
    assert (diff > 40).mean() < 0.03


def test_joint_parents_form_a_tree():
    parents = joint_parents()
    assert parents.tolist().count(-1) == 1 and parents[JOINT_NAMES.index("pelvis")] == -1
    assert JOINT_NAMES[parents[JOINT_NAMES.index("l_elbow")]] == "l_shoulder"
    assert JOINT_NAMES[parents[JOINT_NAMES.index("r_knee")]] == "r_hip"
    assert JOINT_NAMES[parents[JOINT_NAMES.index("neck")]] == "spine"


# ----------------------------------------------------------------------------- checkpoint
@dataclass
class _Sub:
    particles: int = 200
    scales: list = field(default_factory=lambda: [1.0, 0.5])


@dataclass
class _Cfg:
    tracker: _Sub = field(default_factory=_Sub)
    seed: int = 0


def test_checkpoint_round_trip_and_rng(tmp_path):
    cfg = _Cfg()
    ckpt = Checkpoint(tmp_path / "checkpoint.pt", cfg, every=2)
    assert ckpt.load() is None
    g = torch.Generator().manual_seed(7)
    state = TrackerState()
    for t in range(3):
        torch.randn(3, generator=g)
        state.frame_index.append(t)
        state.poses = torch.cat([state.poses, torch.full((1, 39), float(t))])
        state.info.append({"energy": np.float64(t * 0.5), "seconds": 0.1})
        state.rng_state = g.get_state()
        state.extra["particles"] = np.ones((4, 39), np.float32) * t
        saved = ckpt.maybe_save(state)
        assert saved == (t == 1)
    expected_next = torch.randn(5, generator=torch.Generator().set_state(state.rng_state))
    # the checkpoint holds the state after frame 1 (saved every 2 frames)
    back = load_checkpoint(tmp_path / "checkpoint.pt", cfg)
    assert back.frame_index == [0, 1] and back.poses.shape == (2, 39)
    assert back.info[1] == {"energy": 0.5, "seconds": 0.1}
    assert torch.equal(back.extra["particles"], torch.ones(4, 39))
    ckpt.save(state)
    back = Checkpoint(tmp_path / "checkpoint.pt", _Cfg(), every=2).load()
    assert back.frame_index == [0, 1, 2]
    assert torch.equal(torch.randn(5, generator=torch.Generator().set_state(back.rng_state)), expected_next)
    assert not (tmp_path / "checkpoint.pt.tmp").exists()
    assert config_hash(cfg) == config_hash({"seed": 0, "tracker": {"scales": [1.0, 0.5], "particles": 200}})


def test_checkpoint_of_a_plain_dict(tmp_path):
    ckpt = Checkpoint(tmp_path / "checkpoint.pt", {"a": 1}, every=3)
    state = {"frames": [{"t": 0, "pose": [0.0] * 39}], "rng": torch.Generator().manual_seed(1).get_state()}
    assert not ckpt.maybe_save(state, frames_done=1) and ckpt.maybe_save(state, frames_done=3)
    back = Checkpoint(tmp_path / "checkpoint.pt", {"a": 1}).load()
    assert back["frames"] == state["frames"] and torch.equal(back["rng"], state["rng"])
    with pytest.raises(InputError, match="frames_done"):
        ckpt.maybe_save(state)


def test_checkpoint_config_mismatch_names_the_difference(tmp_path):
    ckpt = Checkpoint(tmp_path / "checkpoint.pt", _Cfg(), every=1)
    ckpt.save(TrackerState(frame_index=[0], poses=torch.zeros(1, 39)))
    other = _Cfg(tracker=_Sub(particles=300))
    with pytest.raises(ConfigError, match=r"tracker\.particles: 200 -> 300") as e:
        load_checkpoint(tmp_path / "checkpoint.pt", other)
    assert "\n" not in str(e.value)
    with pytest.raises(InputError, match="no checkpoint"):
        load_checkpoint(tmp_path / "none.pt", other)
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(InputError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "junk.pt", other)
