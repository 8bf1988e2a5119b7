"""Take folder: timeline/offset mapping, undistortion on read, one-line errors on bad input."""

import json

import cv2
import numpy as np
import pytest
import torch

from mocap.cameras import Camera, CameraSet, write_cameras_json
from mocap.errors import InputError
from mocap.take import Take


def make_take(root, n=6, offsets=None, dist=(0, 0, 0, 0, 0), size=(64, 48)):
    W, H = size
    (root / "videos").mkdir(parents=True)
    cams = []
    for name in ["a", "b"]:
        vw = cv2.VideoWriter(str(root / "videos" / f"{name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, (W, H))
        for i in range(n):
            img = np.full((H, W, 3), 20 * i, np.uint8)
            vw.write(img)
        vw.release()
        K = torch.tensor([[60.0, 0, W / 2], [0, 60.0, H / 2], [0, 0, 1]])
        cams.append(Camera(name, W, H, 30.0, K, torch.tensor(dist, dtype=torch.float64), torch.eye(3), torch.tensor([0.0, 0, 3])))
    write_cameras_json(root / "cameras.json", CameraSet(cams))
    if offsets is not None:
        (root / "sync.json").write_text(json.dumps({"offsets": offsets}))
    return root


def test_timeline_and_offsets(tmp_path):
    take = Take.open(make_take(tmp_path, offsets={"a": 0, "b": 2}))
    assert take.names == ["a", "b"] and take.num_frames == 4
    assert take.video_frame("b", 1) == 3
    # frame values encode the video frame index (20 * i), MJPG is near-lossless on flat images
    assert abs(int(take.frame("b", 1).mean()) - 60) <= 2
    assert take.frames(0).shape == (2, 48, 64, 3)
    assert take.camera_frames(1) == {"a": 1, "b": 3}


def test_subset_and_errors(tmp_path):
    root = make_take(tmp_path / "t", offsets={"a": 0, "b": 1})
    assert Take.open(root, cameras=["b"]).names == ["b"]
    with pytest.raises(InputError, match="camera 'c'"):
        Take.open(root, cameras=["c"])
    with pytest.raises(InputError, match="not found"):
        Take.open(tmp_path / "nope")
    (root / "sync.json").write_text(json.dumps({"offsets": {"a": -1, "b": 0}}))
    with pytest.raises(InputError, match="offset of 'a'"):
        Take.open(root)
    (root / "sync.json").write_text(json.dumps({"offsets": {"a": 9, "b": 0}}))
    with pytest.raises(InputError, match="leaves no frames"):
        Take.open(root)
    (root / "sync.json").unlink()
    with pytest.raises(InputError, match="outside"):
        Take.open(root).frame("a", 99)
    (root / "init.json").write_text("{not json")
    with pytest.raises(InputError, match="init.json"):
        Take.open(root)
    (root / "init.json").unlink()
    with pytest.raises(InputError, match="gt/init.json"):
        Take.open(root, init="gt")
    (root / "videos" / "b.avi").write_bytes(b"garbage")
    with pytest.raises(InputError, match="b.avi"):
        Take.open(root)


def test_distorted_camera_is_undistorted_once(tmp_path):
    take = Take.open(make_take(tmp_path, dist=(0.1, 0, 0, 0, 0)))
    assert take.raw_cameras["a"].has_distortion and not take.cameras["a"].has_distortion
    assert take.frame("a", 0).shape == (48, 64, 3)
