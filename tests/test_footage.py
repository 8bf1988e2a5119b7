"""Reading phone footage: rotation metadata, downscaled reading with rescaled intrinsics, and
variable or unequal frame rates refused with one line (small videos written here with PyAV)."""

import json
from fractions import Fraction

import av
import cv2
import numpy as np
import pytest
import torch

from mocap.cameras import Camera, CameraSet, write_cameras_json
from mocap.errors import InputError
from mocap.take import Take, VideoReader, probe_video, rotate_frame

W, H = 64, 32


def pattern(i: int) -> np.ndarray:
    """RGB (H, W, 3): grey ramp by frame, a white block at the top-left, a red one top-right."""
    img = np.full((H, W, 3), 40 + 10 * i, np.uint8)
    img[:8, :16] = 255
    img[:8, -16:] = (255, 0, 0)
    return img


def write_video(path, n=6, fps=30, rotation=0, pts=None, size=(W, H)):
    """H.264 mp4 of ``n`` pattern frames; ``rotation``: CCW display rotation (PyAV's convention);
    ``pts``: frame timestamps in 1/fps units (default 0..n-1)."""
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=Fraction(fps))
        s.width, s.height, s.pix_fmt = size[0], size[1], "yuv420p"
        s.options = {"crf": "10"}
        if rotation:
            s.set_display_rotation(rotation)
        for i, p in enumerate(pts if pts is not None else range(n)):
            img = cv2.resize(pattern(i), size, interpolation=cv2.INTER_NEAREST)
            f = av.VideoFrame.from_ndarray(img, format="rgb24")
            f.pts = p
            for packet in s.encode(f):
                c.mux(packet)
        for packet in s.encode():
            c.mux(packet)
    return path


def make_take(root, videos: dict, sizes: dict, fps=30.0):
    (root / "videos").mkdir(parents=True)
    cams = []
    for name, kwargs in videos.items():
        write_video(root / "videos" / f"{name}.mp4", **kwargs)
        w, h = sizes[name]
        K = torch.tensor([[50.0, 0, w / 2], [0, 50.0, h / 2], [0, 0, 1]])
        cams.append(Camera(name, w, h, fps, K, None, torch.eye(3), torch.tensor([0.0, 0, 3])))
    write_cameras_json(root / "cameras.json", CameraSet(cams))
    return root


def test_rotation_metadata_is_applied(tmp_path):
    path = write_video(tmp_path / "r.mp4", rotation=90)  # PyAV: counter-clockwise degrees
    info = probe_video(path)
    assert info.rotation == 270  # clockwise degrees: 90 counter-clockwise
    assert (info.width, info.height) == (H, W)
    reader = VideoReader(path)
    img = reader.read(0)
    assert img.shape == (W, H, 3)
    # turned a quarter counter-clockwise: the white top-left block is now bottom-left, the red
    # top-right block top-left
    assert img[-4, 2].min() > 200
    assert img[2, 2, 0] > 200 and img[2, 2, 1] < 60
    # our own rotation (used where the backend cannot rotate) gives the same picture
    cap = cv2.VideoCapture(str(path))
    cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 0)
    ok, raw = cap.read()
    assert ok and raw.shape == (H, W, 3)
    mine = cv2.cvtColor(rotate_frame(raw, info.rotation), cv2.COLOR_BGR2RGB)
    assert np.abs(mine.astype(int) - img.astype(int)).max() <= 2
    # the reader's own turning (a backend without automatic orientation) gives the same frames
    own = VideoReader(path, backend_orientation=False)
    assert own._turn == 270 and np.abs(own.read(0).astype(int) - img.astype(int)).max() <= 2
    # and a later frame reached by seeking is upright too
    assert reader.read(4).shape == (W, H, 3) and reader.read(1).shape == (W, H, 3)
    assert np.abs(own.read(4).astype(int) - reader.read(4).astype(int)).max() <= 2


@pytest.mark.parametrize("ccw,cw", [(0, 0), (-90, 90), (180, 180)])
def test_rotation_conventions(tmp_path, ccw, cw):
    info = probe_video(write_video(tmp_path / "v.mp4", n=3, rotation=ccw))
    assert info.rotation == cw
    a = np.arange(6).reshape(2, 3)
    assert rotate_frame(a, 90).tolist() == [[3, 0], [4, 1], [5, 2]]
    assert rotate_frame(a, 270).tolist() == [[2, 5], [1, 4], [0, 3]]
    with pytest.raises(InputError, match="multiple of 90"):
        rotate_frame(a, 45)


def test_take_with_rotated_video(tmp_path):
    root = make_take(tmp_path / "ok", {"a": {"rotation": 90}, "b": {}}, {"a": (H, W), "b": (W, H)})
    take = Take.open(root)
    assert take.frame("a", 0).shape == (W, H, 3) and take.frame("b", 0).shape == (H, W, 3)
    # a calibration of the coded (unturned) frame does not fit the upright video
    bad = make_take(tmp_path / "bad", {"a": {"rotation": 90}}, {"a": (W, H)})
    with pytest.raises(InputError, match="rotation metadata"):
        Take.open(bad)


def test_downscaled_reading_rescales_intrinsics(tmp_path):
    root = make_take(tmp_path / "t", {"a": {"size": (128, 64)}}, {"a": (128, 64)})
    full = Take.open(root)
    half = Take.open(root, scale=0.5)
    assert half.frame("a", 2).shape == (32, 64, 3)
    expect = cv2.resize(full.frame("a", 2), (64, 32), interpolation=cv2.INTER_AREA)
    assert np.array_equal(half.frame("a", 2), expect)
    K, K2 = full.cameras["a"].K, half.cameras["a"].K
    assert K2[0, 0] == pytest.approx(K[0, 0] / 2) and K2[1, 1] == pytest.approx(K[1, 1] / 2)
    assert K2[0, 2] == pytest.approx(0.5 * (K[0, 2] + 0.5) - 0.5)
    # a world point projects to the same place in the half-size image, up to the pixel mapping
    X = torch.tensor([[0.1, -0.05, 0.0]], dtype=torch.float64)
    uv, _ = full.cameras["a"].project(X)
    uv2, _ = half.cameras["a"].project(X)
    assert torch.allclose(uv2, 0.5 * (uv + 0.5) - 0.5)
    with pytest.raises(InputError, match="scale"):
        Take.open(root, scale=2.0)


def test_variable_frame_rate_is_refused(tmp_path):
    steady = probe_video(write_video(tmp_path / "cfr.mp4", n=8))
    assert not steady.variable_rate and steady.fps == pytest.approx(30, rel=1e-3)
    vfr = probe_video(write_video(tmp_path / "vfr.mp4", pts=[0, 1, 2, 4, 5, 6, 8, 9]))
    assert vfr.variable_rate and vfr.off_steps == 2
    assert vfr.interval_range[1] == pytest.approx(2 / 30, rel=1e-3)
    root = make_take(tmp_path / "t", {"a": {"pts": [0, 1, 2, 4, 5, 6, 8, 9]}, "b": {"n": 8}},
                     {"a": (W, H), "b": (W, H)})
    with pytest.raises(InputError, match=r"a.mp4: variable frame rate .*--fps 30") as e:
        Take.open(root)
    assert "\n" not in str(e.value)


def test_unequal_frame_rates_are_refused(tmp_path):
    root = make_take(tmp_path / "t", {"a": {"fps": 30}, "b": {"fps": 60}}, {"a": (W, H), "b": (W, H)})
    with pytest.raises(InputError, match=r"different frame rates \(a 30 fps, b 60 fps\)"):
        Take.open(root)
    # a single camera of the two is fine
    assert Take.open(root, cameras=["b"]).names == ["b"]
    (root / "sync.json").write_text(json.dumps({"offsets": {"a": 0, "b": 0}}))
    with pytest.raises(InputError, match="different frame rates"):
        Take.open(root)


def _levels(path) -> list[int]:
    """The grey level of every frame's ramp pixel (pattern(i) has 40 + 10 i there)."""
    from mocap.synth.video import read_frames

    return [int(round((int(f[-1, W // 2].mean()) - 40) / 10)) for f in read_frames(path)]


def test_normalize_resamples_to_one_timeline(tmp_path):
    from mocap.sync.timeline import normalize_video, plan_video

    vfr = write_video(tmp_path / "vfr.mp4", pts=[0, 1, 2, 4, 5, 6, 8, 9])
    with pytest.raises(InputError, match="variable frame rate"):
        plan_video(vfr)
    plan = plan_video(vfr, fps=30)
    assert plan.reencode and "variable rate -> 30 fps" in plan.reasons[0]
    n = normalize_video(plan, tmp_path / "cfr.mp4", progress=False)
    # ticks 0..9 at 1/30 s: the held frames repeat the nearer (earlier on a tie) source frame
    assert n == 10 and _levels(tmp_path / "cfr.mp4") == [0, 1, 2, 2, 3, 4, 5, 5, 6, 7]
    assert not probe_video(tmp_path / "cfr.mp4").variable_rate
    # 60 fps -> 30 fps keeps every other frame
    fast = write_video(tmp_path / "60.mp4", n=10, fps=60)
    n = normalize_video(plan_video(fast, fps=30), tmp_path / "30.mp4", progress=False)
    assert n == 5 and _levels(tmp_path / "30.mp4") == [0, 2, 4, 6, 8]
    assert probe_video(tmp_path / "30.mp4").fps == pytest.approx(30, rel=1e-3)


def test_normalize_turns_and_downscales(tmp_path):
    from mocap.sync.timeline import normalize_video, plan_video, target_size

    assert target_size(1920, 1080, 960) == (960, 540) and target_size(640, 360, 960) == (640, 360)
    src = write_video(tmp_path / "r.mp4", rotation=90, size=(128, 64))
    assert not plan_video(write_video(tmp_path / "plain.mp4", n=2)).reencode
    plan = plan_video(src, max_width=32)
    assert (plan.width, plan.height) == (32, 64) and plan.reencode
    normalize_video(plan, tmp_path / "n.mp4", progress=False)
    out = probe_video(tmp_path / "n.mp4")
    assert (out.width, out.height, out.rotation) == (32, 64, 0)
    ref = cv2.resize(VideoReader(src).read(1), (32, 64), interpolation=cv2.INTER_AREA)
    assert np.abs(VideoReader(tmp_path / "n.mp4").read(1).astype(int) - ref.astype(int)).mean() < 4
