"""BVH reading, writing and the 39-DoF skeleton's motion.bvh: smoke -> shape -> errors -> accuracy."""

import numpy as np
import pytest
import torch

from mocap.errors import MotionError
from mocap.motion import DEFAULT_MOTION, clip_from_bvh, format_bvh, parse_bvh, read_bvh
from mocap.motion.clip import CMU_UNIT, guess_units, is_reference_frame
from mocap.motion.export import pose_bvh, read_pose_bvh_joints, write_pose_bvh
from mocap.motion.names import CMU_JOINTS


def test_read_default_motion():
    b = read_bvh(DEFAULT_MOTION)
    assert b.num_joints == 31 and b.num_frames == 76
    assert b.names[0] == "Hips" and "LeftHandIndex1" in b.names
    assert abs(b.fps - 30.0) < 0.01
    assert is_reference_frame(b)  # frame 0 is the converter's reference pose


def test_forward_kinematics_shapes():
    b = read_bvh(DEFAULT_MOTION)
    G, p = b.forward_kinematics()
    assert G.shape == (76, 31, 3, 3) and p.shape == (76, 31, 3)
    assert np.allclose(G @ np.swapaxes(G, -1, -2), np.eye(3), atol=1e-9)
    ends = b.end_site_positions(G, p)
    assert set(ends) == {j for j in b.end_sites} and ends[5].shape == (76, 3)


def test_units_and_aliases():
    b = read_bvh(DEFAULT_MOTION)
    assert guess_units(b) == CMU_UNIT
    clip = clip_from_bvh(b)
    assert "LeftHandFinger1" in clip.names and "LeftHandIndex1" not in clip.names
    assert clip.num_frames == 75 and clip.fps == 30.0
    # standing: the root about a metre above the floor, z up
    assert 0.8 < clip.root[:, 2].mean() < 1.1


def test_text_round_trip():
    b = read_bvh(DEFAULT_MOTION)
    b2 = parse_bvh(format_bvh(b))
    assert b2.names == b.names and np.array_equal(b2.parents, b.parents)
    assert np.allclose(b2.values, b.values, atol=1e-5) and np.allclose(b2.offsets, b.offsets)


@pytest.mark.parametrize(
    "text, match",
    [
        ("hello", "not a BVH"),
        ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n}\n", "no MOTION"),
        ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 1 Wrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0\n",
         "unknown channel"),
        ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 2 Xposition Yposition\n}\nMOTION\nFrames: 3\n"
         "Frame Time: 0.1\n0 0\n1 1\n", "data for 2"),
        ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 x\n}\nMOTION\nFrames: 0\nFrame Time: 0.1\n", "expected a number"),
        ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nMOTION\nFrames: 0\nFrame Time: 0.1\n", "unclosed"),
    ],
)
def test_malformed_files(text, match):
    with pytest.raises(MotionError, match=match):
        parse_bvh(text)


def test_missing_file(tmp_path):
    with pytest.raises(MotionError, match="not found"):
        read_bvh(tmp_path / "nope.bvh")


def test_unknown_joints_list_expected_names():
    b = read_bvh(DEFAULT_MOTION)
    b.names = [n.replace("LeftForeArm", "lradius") for n in b.names]
    with pytest.raises(MotionError, match="lradius") as e:
        clip_from_bvh(b)
    assert "expected names" in str(e.value) and all(n in str(e.value) for n in CMU_JOINTS)
    assert "\n" not in str(e.value)


def test_39dof_bvh_hierarchy(body):
    bvh = pose_bvh(body, body.rest_pose(2), fps=60)
    assert bvh.channels[0][:3] == ("Xposition", "Yposition", "Zposition")
    assert all(len(c) == 3 for c in bvh.channels[1:])
    assert abs(bvh.frame_time - 1 / 60) < 1e-9
    # Y up, centimetres: the neck is about 40 cm above the spine joint
    off = bvh.offsets[bvh.names.index("neck")]
    assert off[1] > 30 and abs(off[0]) < 1


def test_39dof_bvh_round_trip(body, tmp_path):
    g = torch.Generator().manual_seed(3)
    T = 12
    pose = torch.rand(T, 39, generator=g) * 2 - 1
    pose[:, :3] *= 0.8
    pose[:, 3:6] *= 3.0  # any global orientation
    pose = body.clamp(pose)
    path = write_pose_bvh(tmp_path / "motion.bvh", body, pose, fps=60)
    J = read_pose_bvh_joints(path)
    ref = body(pose).joints.double().numpy()
    assert J.shape == ref.shape
    assert np.abs(J - ref).max() < 1e-4


def test_read_pose_bvh_refuses_other_skeleton():
    with pytest.raises(MotionError, match="expected joints"):
        read_pose_bvh_joints(DEFAULT_MOTION)
