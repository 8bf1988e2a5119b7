"""Key-frame keypoint offsets: shapes, errors, that an offset rides its segment, that a known
detector bias is recovered, and that what the cameras cannot see stays at zero."""

import numpy as np
import pytest
import torch

from mocap.cameras import project
from mocap.energy.keypoint_offsets import fit_keypoint_offsets, offset_keypoints
from mocap.energy.keypoints import KeypointObservation
from mocap.errors import InputError
from mocap.synth.camera_paths import look_at


def _ring(azimuths_deg, distance=4.0, height=1.0):
    """Cameras on a circle around the origin, looking at (0, 0, 1): K, R, t (C, ...)."""
    a = np.radians(np.asarray(azimuths_deg, float))
    eye = np.stack([distance * np.cos(a), distance * np.sin(a), np.full_like(a, height)], -1)
    R = look_at(eye, np.array([0.0, 0.0, 1.0]))
    t = -np.einsum("cij,cj->ci", R, eye)
    K = np.array([[400.0, 0, 240], [0, 400.0, 135], [0, 0, 1]])
    C = len(a)
    return (torch.tensor(np.broadcast_to(K, (C, 3, 3)).copy()), torch.tensor(R), torch.tensor(t))


def _pose(body64):
    pose = body64.rest_pose(1)
    # stand the actor at the origin, whatever the rest pose's placement
    kp = offset_keypoints(body64, pose)
    pose[0, 0:3] -= kp[0].mean(0) - torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    return pose


def _detections(body64, pose, offsets, cams, sigma=5.0):
    K, R, t = cams
    X = offset_keypoints(body64, pose, offsets)  # (1, 17, 3)
    uv, _ = project(X[:, None], K[None], R[None], t[None])
    return KeypointObservation(uv[0], torch.ones(K.shape[0], 17, dtype=torch.float64), K, R, t, sigma)


def test_shape_and_zero(body64):
    pose = body64.rest_pose(3)
    kp = offset_keypoints(body64, pose)
    assert kp.shape == (3, 17, 3)
    assert torch.equal(offset_keypoints(body64, pose, torch.zeros(17, 3, dtype=torch.float64)), kp)


def test_errors(body64):
    pose = body64.rest_pose(1)
    with pytest.raises(InputError, match="offsets"):
        offset_keypoints(body64, pose, torch.zeros(5, 3, dtype=torch.float64))
    obs = _detections(body64, _pose(body64), None, _ring([0, 90]))
    with pytest.raises(InputError, match="one keypoint observation per pose"):
        fit_keypoint_offsets(body64, body64.rest_pose(2), [obs])
    with pytest.raises(InputError, match="prior"):
        fit_keypoint_offsets(body64, _pose(body64), [obs], prior=0.0)


def test_offset_rides_its_segment(body64):
    """A global rotation of the body rotates the offset with it."""
    d = 0.05 * torch.randn(17, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    pose = _pose(body64)
    turned = pose.clone()
    turned[0, 5] += 0.7  # root_rz: a twist about the vertical
    shift0 = offset_keypoints(body64, pose, d) - offset_keypoints(body64, pose)
    shift1 = offset_keypoints(body64, turned, d) - offset_keypoints(body64, turned)
    assert torch.allclose(shift0.norm(dim=-1), shift1.norm(dim=-1), atol=1e-9)
    assert not torch.allclose(shift0, shift1, atol=1e-3)


def test_recovers_a_known_bias(body64):
    """Detections made with known offsets, four cameras all around: the fit finds them."""
    g = torch.Generator().manual_seed(1)
    d_true = 0.06 * torch.randn(17, 3, generator=g, dtype=torch.float64)
    pose = _pose(body64)
    obs = _detections(body64, pose, d_true, _ring([0, 90, 180, 270]))
    d = fit_keypoint_offsets(body64, pose, [obs], prior=1.0, iterations=200)
    assert (d - d_true).norm(dim=-1).max() < 0.005
    # and the offsets explain the detections: the residual at the true pose drops
    from mocap.energy.keypoints import keypoint_term

    before = keypoint_term(offset_keypoints(body64, pose), obs)
    after = keypoint_term(offset_keypoints(body64, pose, d), obs)
    assert after < 0.01 * before


def test_unseen_depth_stays_zero(body64):
    """Two cameras 5 degrees apart barely see depth: the ridge keeps the offsets' depth near 0
    while the image-plane part is recovered."""
    d_true = torch.zeros(17, 3, dtype=torch.float64)
    d_true[:, 2] = 0.06  # up: seen by both cameras
    pose = _pose(body64)
    cams = _ring([0, 5])
    obs = _detections(body64, pose, d_true, cams)
    d = fit_keypoint_offsets(body64, pose, [obs])
    # world displacement of each keypoint, split into the viewing direction and the rest
    X0 = offset_keypoints(body64, pose)[0]
    shift = offset_keypoints(body64, pose, d)[0] - X0
    true_shift = offset_keypoints(body64, pose, d_true)[0] - X0
    assert true_shift[:, 2].abs().mean() > 0.05  # the rest-space offset is (mostly) vertical here
    view = cams[1][0, 2]  # camera 0's optical axis in the world
    along = (shift @ view).abs()
    assert along.max() < 0.02
    assert (shift[:, 2] - true_shift[:, 2]).abs().mean() < 0.02


def test_inverse_kinematics_aims_the_offset_keypoints(body64):
    """The re-initialization's IK with the actor's offsets lands on the pose whose offset keypoints
    were observed; without them it is pulled off by the bias."""
    from mocap.init.config import IKConfig
    from mocap.init.ik import fit_pose

    truth = _pose(body64)
    truth[0, 6:] = 0.2 * torch.sin(torch.arange(33, dtype=torch.float64))  # a non-rest pose
    truth = body64.clamp(truth)
    offsets = torch.zeros(17, 3, dtype=torch.float64)
    offsets[:, 0] = 0.04  # a 4 cm detector bias along x
    offsets[0] = torch.tensor([0.0, 0.06, 0.03], dtype=torch.float64)
    X = offset_keypoints(body64, truth, offsets)
    w = torch.ones(1, 17, dtype=torch.float64)
    start = truth.clone()
    start[0, :3] += torch.tensor([0.05, -0.03, 0.02], dtype=torch.float64)
    cfg = IKConfig(lm_iterations=40)
    with_off, _ = fit_pose(body64, X, w, None, cfg, init=start, offsets=offsets)
    without, _ = fit_pose(body64, X, w, None, cfg, init=start)

    def err(pose):
        return float((offset_keypoints(body64, pose) - offset_keypoints(body64, truth)).norm(dim=-1).mean())

    assert err(with_off) < 0.01  # within 1 cm of the true (anny) keypoints
    assert err(without) > 2 * err(with_off)
