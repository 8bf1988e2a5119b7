"""Clips, resampling, extension, driving anny with a clip, and the 39-DoF fit."""

import numpy as np
import pytest
import torch

from mocap.errors import MotionError
from mocap.motion import DEFAULT_MOTION, extend, load_clip, resample
from mocap.motion.drive import AnnyDriver, coco_keypoints, joint_positions
from mocap.motion.fit import fit_poses

PHENOTYPE = {"gender": 0.8, "age": 0.6, "muscle": 0.4, "weight": 0.65, "height": 0.3, "proportions": 0.6}


@pytest.fixture(scope="module")
def clip60():
    return resample(load_clip(DEFAULT_MOTION), 60)


def test_resample_keeps_common_instants():
    c30 = load_clip(DEFAULT_MOTION)
    c60 = resample(c30, 60)
    assert c60.fps == 60 and c60.num_frames == 2 * c30.num_frames - 1
    assert np.allclose(c60.rotations[::2], c30.rotations, atol=1e-9)
    assert np.allclose(c60.root[::2], c30.root)
    # in-between frames lie between their neighbours
    mid = c60.root[1::2]
    assert np.allclose(mid, (c30.root[:-1] + c30.root[1:]) / 2)


def test_extend_exact_length_and_smooth(clip60):
    _, p0 = clip60.world()
    step0 = np.linalg.norm(np.diff(p0, axis=0), axis=-1).max()
    for mode in ("loop", "mirror"):
        e = extend(clip60, 400, mode)
        assert e.num_frames == 400 and "extended" in e.notes[-1]
        _, p = e.world()
        step = np.linalg.norm(np.diff(p, axis=0), axis=-1).max()
        assert step < 1.3 * step0, mode  # no jump at the seams
    # a loop keeps walking forward: it covers more ground than the clip
    e = extend(clip60, 400, "loop")
    assert np.linalg.norm(e.root[-1, :2] - e.root[0, :2]) > 2 * np.linalg.norm(clip60.root[-1, :2] - clip60.root[0, :2])
    # a long enough clip is only cut to the take
    assert extend(clip60, 50).num_frames == 50


def test_extend_refuses(clip60):
    with pytest.raises(MotionError, match="asks for 400"):
        extend(clip60, 400, "refuse")
    with pytest.raises(MotionError, match="unknown extension mode"):
        extend(clip60, 400, "stretch")


@pytest.fixture(scope="module")
def driven(clip60):
    drv = AnnyDriver(PHENOTYPE)
    return drv, drv.drive(clip60.frames(slice(0, 24, 4)))


def test_drive_shapes_and_floor(driven):
    drv, body = driven
    T = 6
    assert body.vertices.shape[0] == T and body.heads.shape == (T, 31, 3)
    assert abs(float(body.vertices[..., 2].min())) < 0.03  # feet on the floor
    assert 1.4 < float(body.vertices[0, :, 2].max()) < 2.0
    assert joint_positions(body).shape == (T, 23, 3)
    kp = coco_keypoints(body)
    assert kp.shape == (T, 17, 3) and float(kp[0, 0, 2]) > 1.3  # the nose is up


def test_drive_follows_bvh_bone_directions(clip60, driven):
    """Every limb bone of the driven anny rig points where the BVH bone points, and so does the hip line."""
    drv, body = driven
    sub = clip60.frames(slice(0, 24, 4))
    _, P = sub.world()
    ci = {n: k for k, n in enumerate(sub.names)}
    bi = {n: k for k, n in enumerate(body.bone_names)}
    for a, b in [("LeftArm", "LeftForeArm"), ("LeftForeArm", "LeftHand"), ("RightArm", "RightForeArm"),
                 ("LeftUpLeg", "LeftLeg"), ("LeftLeg", "LeftFoot"), ("RightLeg", "RightFoot"),
                 ("RightUpLeg", "LeftUpLeg")]:  # the last pair: the pelvis' hip line
        d_bvh = P[:, ci[b]] - P[:, ci[a]]
        d_anny = (body.heads[:, bi[b]] - body.heads[:, bi[a]]).numpy()
        cos = (d_bvh * d_anny).sum(-1) / np.linalg.norm(d_bvh, axis=-1) / np.linalg.norm(d_anny, axis=-1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.0, (a, b)


def test_fit_recovers_a_model_pose():
    """On a body the 39-DoF model can express exactly, the fit finds it (sub-millimetre)."""
    from mocap.body import BodyModel

    model = BodyModel.create(PHENOTYPE)
    g = torch.Generator().manual_seed(1)
    pose = model.clamp((torch.rand(2, 39, generator=g) * 2 - 1) * 0.5)
    pose[1] = model.clamp(pose[0] + 0.05 * (torch.rand(39, generator=g) - 0.5))
    out = model(pose)
    fit = fit_poses(model, out.vertices, out.joints)
    assert fit.residual_cm.max() < 0.1
    assert fit.pose.shape == (2, 39)


def test_fit_true_anny_motion(driven):
    from mocap.body import BodyModel

    drv, body = driven
    model = BodyModel.create(PHENOTYPE)
    V = body.vertices[:, model.full_index]
    fit = fit_poses(model, V, joint_positions(body))
    # what 17 segments cannot say about 31 bones: about a centimetre
    assert fit.residual_cm.mean() < 1.5 and fit.joint_residual_cm.mean() < 1.5
    assert torch.equal(model.clamp(fit.pose), fit.pose)
