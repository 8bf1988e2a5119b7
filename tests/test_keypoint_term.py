"""The 2D keypoint term beside E_opt: shapes, errors, a loop reference, gradients, and that it
prefers the true pose."""

import math

import pytest
import torch

from mocap.energy.keypoints import KeypointObservation, keypoint_term
from mocap.errors import InputError


def _cameras(C=2, dtype=torch.float64):
    K = torch.tensor([[300.0, 0, 160], [0, 300.0, 90], [0, 0, 1]], dtype=dtype).expand(C, 3, 3).clone()
    R = torch.eye(3, dtype=dtype).expand(C, 3, 3).clone()
    t = torch.tensor([[0.0, 0.0, 4.0], [0.3, 0.0, 4.2]], dtype=dtype)[:C]
    return K, R, t


def _obs(B=3, C=2, seed=0, sigma=5.0):
    g = torch.Generator().manual_seed(seed)
    K, R, t = _cameras(C)
    uv = 160 + 40 * torch.randn(C, 17, 2, generator=g, dtype=torch.float64)
    conf = torch.rand(C, 17, generator=g, dtype=torch.float64)
    conf[conf < 0.3] = 0.0
    kp = 0.4 * torch.randn(B, 17, 3, generator=g, dtype=torch.float64)
    return kp, KeypointObservation(uv, conf, K, R, t, sigma)


def _reference(kp, o):
    """Plain loops over poses, views and keypoints."""
    out = []
    for b in range(kp.shape[0]):
        num = den = 0.0
        for c in range(o.uv.shape[0]):
            for k in range(17):
                Xc = o.R[c] @ kp[b, k] + o.t[c]
                if Xc[2] <= 0 or o.conf[c, k] == 0:
                    continue
                u = o.K[c, 0, 0] * Xc[0] / Xc[2] + o.K[c, 0, 2]
                v = o.K[c, 1, 1] * Xc[1] / Xc[2] + o.K[c, 1, 2]
                r2 = float((u - o.uv[c, k, 0]) ** 2 + (v - o.uv[c, k, 1]) ** 2) / o.sigma**2
                num += float(o.conf[c, k]) * 2 * (math.sqrt(1 + r2) - 1)
                den += float(o.conf[c, k])
        out.append(num / den if den else 0.0)
    return torch.tensor(out, dtype=torch.float64)


def test_shape():
    kp, o = _obs(B=4)
    assert keypoint_term(kp, o).shape == (4,)


def test_errors():
    kp, o = _obs()
    with pytest.raises(InputError, match="kp3d"):
        keypoint_term(kp[:, :5], o)
    with pytest.raises(InputError, match="uv"):
        KeypointObservation(o.uv[:, :5], o.conf, o.K, o.R, o.t, 5.0)
    with pytest.raises(InputError, match="sigma"):
        KeypointObservation(o.uv, o.conf, o.K, o.R, o.t, 0.0)


def test_matches_loop_reference():
    kp, o = _obs(B=5, seed=3)
    assert torch.allclose(keypoint_term(kp, o), _reference(kp, o), rtol=1e-10, atol=1e-12)


def test_unseen_keypoints_cost_nothing():
    kp, o = _obs()
    o.conf.zero_()
    assert (keypoint_term(kp, o) == 0).all()


def test_gradcheck():
    kp, o = _obs(B=2, seed=5)
    kp = kp.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: keypoint_term(x, o), (kp,))


def test_prefers_the_pose_that_produced_the_detections(body):
    """Detections = projections of a pose plus 2 px noise: that pose scores below limb perturbations."""
    from mocap.init.ik import model_keypoints

    K, R, t = _cameras(2, torch.float32)
    pose = body.rest_pose(1)
    pose[0, 2] = 0.0
    kp = model_keypoints(body, pose)
    from mocap.cameras import project

    uv, _ = project(kp[:, None], K[None], R[None], t[None])
    g = torch.Generator().manual_seed(0)
    o = KeypointObservation(uv[0] + 2 * torch.randn(uv[0].shape, generator=g), torch.ones(2, 17), K, R, t, 5.0)
    wrong = pose.repeat(20, 1)
    wrong[:, 6:] += 0.3 * torch.randn(20, 33, generator=g)
    wrong = body.clamp(wrong)
    e = keypoint_term(model_keypoints(body, torch.cat([pose, wrong])), o)
    assert (e[0] < e[1:]).all()
