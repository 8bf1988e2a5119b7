"""Body model: skeleton, kinematics, skinning, Jacobian (smoke -> shape -> error -> accuracy)."""

import math

import pytest
import torch

from mocap.body import DOF_NAMES, NUM_DOFS, SEGMENT_NAMES, kinematics
from mocap.body.partition import DEFAULT_PARTITION, particle_count, resolve_partition
from mocap.body.skeleton import Skeleton
from mocap.errors import ConfigError, InputError


def random_pose(body, n, scale=0.4, seed=0):
    g = torch.Generator().manual_seed(seed)
    pose = torch.randn(n, NUM_DOFS, generator=g, dtype=body.dtype) * scale
    pose[:, :3] *= 0.5
    return body.clamp(pose)


# ----------------------------------------------------------------------------- smoke / shape


def test_shapes(body):
    out = body(body.rest_pose(3))
    V = body.num_vertices
    assert out.vertices.shape == (3, V, 3)
    assert out.joints.shape == (3, len(body.joint_names), 3)
    assert out.keypoints.shape == (3, 17, 3)
    assert out.segment_R.shape == (3, len(SEGMENT_NAMES), 3, 3)
    assert body.faces.shape[1] == 3 and 4500 <= body.faces.shape[0] <= 5000
    assert len(DOF_NAMES) == 39


def test_rest_pose_gives_rest_mesh(body):
    out = body(body.rest_pose(1))
    assert torch.allclose(out.vertices[0], body.rest, atol=1e-6)
    # standing on the floor, about a person's height, facing -y
    assert abs(float(body.rest[:, 2].min())) < 5e-3
    assert 1.4 < float(body.rest[:, 2].max()) < 2.0


def test_weights_sum_to_one(body):
    assert torch.allclose(body.weights.sum(-1), torch.ones(body.num_vertices), atol=1e-5)
    assert (body.weights >= 0).all()


# ----------------------------------------------------------------------------- errors


def test_bad_pose_inputs(body):
    with pytest.raises(InputError, match="shape"):
        body(torch.zeros(2, 38))
    bad = body.rest_pose(1)
    bad[0, 7] = float("nan")
    with pytest.raises(InputError, match="NaN"):
        body(bad)
    with pytest.raises(InputError, match="l_knee_flx"):
        body.pose_from_dict({"l_knee_flx": 1.0})


def test_partition_covers_all_dofs_and_errors():
    stages = resolve_partition(DEFAULT_PARTITION)
    covered = sorted(i for v in stages.values() for i in v)
    assert covered == list(range(39))
    sizes = {k: particle_count(len(v)) for k, v in stages.items()}
    assert sizes == {"torso": 62, "left_arm": 56, "right_arm": 56, "left_leg": 52, "right_leg": 52}
    with pytest.raises(ConfigError, match="uncovered"):
        resolve_partition({"torso": ["root"]})
    with pytest.raises(ConfigError, match="matches no DoF"):
        resolve_partition({"a": ["elbowz"]}, require_all=False)
    with pytest.raises(ConfigError, match="in stages"):
        resolve_partition({"a": ["root"], "b": ["root_tx"]}, require_all=False)


# ----------------------------------------------------------------------------- accuracy


def test_hand_made_chain():
    """Two revolute joints about z at (0,0,0) and (1,0,0): a planar arm of hand-known pose."""
    skel = Skeleton(
        axes=torch.tensor([[0.0, 0, 1], [0.0, 0, 1]], dtype=torch.float64),
        points=torch.tensor([[0.0, 0, 0], [1.0, 0, 0]], dtype=torch.float64),
        dof_parent=torch.tensor([-1, 0]),
        segment_dof=torch.tensor([-1, 0, 1]),
        segment_parent=torch.tensor([-1, 0, 1]),
        root_center=torch.zeros(3, dtype=torch.float64),
        lower=torch.full((8,), -math.inf, dtype=torch.float64),
        upper=torch.full((8,), math.inf, dtype=torch.float64),
        joint_points=torch.zeros(1, 3, dtype=torch.float64),
        joint_segment=torch.tensor([0]),
    )
    a, b = 0.3, 0.5
    R, t = kinematics.joint_transforms(torch.tensor([[a, b]], dtype=torch.float64), skel)
    tip = torch.tensor([2.0, 0, 0], dtype=torch.float64)
    got = R[0, 1] @ tip + t[0, 1]
    want = torch.tensor(
        [math.cos(a) + math.cos(a + b), math.sin(a) + math.sin(a + b), 0.0], dtype=torch.float64
    )
    assert torch.allclose(got, want, atol=1e-12)
    Rz = torch.tensor([[math.cos(a + b), -math.sin(a + b), 0], [math.sin(a + b), math.cos(a + b), 0], [0, 0, 1]], dtype=torch.float64)
    assert torch.allclose(R[0, 1], Rz, atol=1e-12)


def test_global_dofs_move_rigidly(body):
    pose = body.rest_pose(1)
    pose[0, :3] = torch.tensor([1.0, -2.0, 0.5])
    out = body(pose)
    assert torch.allclose(out.vertices[0], body.rest + pose[0, :3], atol=1e-5)
    pose = body.rest_pose(1)
    pose[0, 5] = math.pi / 2  # quarter turn about z through the pelvis
    v = body(pose).vertices[0]
    c = body.skeleton.root_center
    d = body.rest - c
    expect = torch.stack([-d[:, 1], d[:, 0], d[:, 2]], -1) + c
    assert torch.allclose(v, expect, atol=1e-5)


def test_knee_flexion_bends_backwards(body):
    pose = body.pose_from_dict({"l_knee_flex": 1.2})[None]
    j = dict(zip(body.joint_names, body(pose).joints[0]))
    j0 = dict(zip(body.joint_names, body(body.rest_pose(1)).joints[0]))
    # the ankle goes back (+y) and up, the knee stays
    assert torch.allclose(j["l_knee"], j0["l_knee"], atol=1e-6)
    assert j["l_ankle"][1] > j0["l_ankle"][1] + 0.2 and j["l_ankle"][2] > j0["l_ankle"][2] + 0.1
    assert torch.allclose(j["r_ankle"], j0["r_ankle"], atol=1e-6)


def test_mirror_symmetric_angles(body):
    """Equal angles on both sides give mirror-image joints (the rest skeleton is symmetric)."""
    names = ["shoulder_flex", "shoulder_abd", "shoulder_twist", "elbow_flex", "hip_flex", "hip_abd", "knee_flex"]
    vals = {}
    for k, n in enumerate(names):
        vals[f"l_{n}"] = 0.2 + 0.1 * k
        vals[f"r_{n}"] = 0.2 + 0.1 * k
    j = dict(zip(body.joint_names, body(body.pose_from_dict(vals)[None]).joints[0]))
    for side in ["wrist", "ankle", "elbow", "knee"]:
        l, r = j[f"l_{side}"], j[f"r_{side}"]
        assert torch.allclose(l, torch.stack([-r[0], r[1], r[2]]), atol=5e-3), side


def test_batch_equals_loop(body):
    pose = random_pose(body, 128)
    batched = body.vertices(pose)
    loop = torch.stack([body.vertices(p[None])[0] for p in pose])
    assert torch.allclose(batched, loop, atol=1e-5)


def test_clamp_limits(body):
    pose = torch.full((2, 39), 10.0)
    c = body.clamp(pose)
    assert torch.equal(c[:, :6], pose[:, :6])  # global DoFs are unbounded
    assert torch.allclose(c[:, 6:], body.skeleton.upper[6:].expand(2, -1))
    assert torch.allclose(body.clamp(-pose)[:, 6:], body.skeleton.lower[6:].expand(2, -1))


def test_analytic_jacobian_matches_autograd(body64):
    pose = random_pose(body64, 3, seed=1)
    verts, J = body64.jacobian(pose)
    for b in range(3):
        Ja = torch.autograd.functional.jacobian(
            lambda p: body64.vertices(p[None])[0], pose[b], vectorize=True, strategy="forward-mode"
        )
        err = (J[b] - Ja).abs().max() / Ja.abs().max()
        assert err < 1e-4, float(err)


def test_linearized_update(body64):
    pose = random_pose(body64, 1, seed=2)
    verts, J = body64.jacobian(pose)
    delta = torch.randn(5, 39, dtype=torch.float64) * 1e-3
    lin = body64.linearized(verts[0], J[0], delta)
    exact = body64.vertices(pose + delta)
    assert (lin - exact).abs().max() < 1e-4


def test_keypoints_match_anny_regressor_at_rest(body64):
    """Our LBS-folded COCO regressor equals anny's regressor applied to the full rest mesh."""
    from mocap.body import anny_source
    from mocap.body.skeleton import COCO17_NAMES

    full = anny_source.full_rest(body64.phenotype)
    reg, labels = anny_source.coco_regressor()
    reg = reg[[labels.index(n) for n in COCO17_NAMES]]
    want = reg @ full["vertices"]
    got = body64(body64.rest_pose(1)).keypoints[0]
    assert torch.allclose(got, want, atol=1e-8)


def test_phenotype_changes_shape():
    from mocap.body import BodyModel

    tall = BodyModel.create({"height": 0.9})
    short = BodyModel.create({"height": 0.1})
    assert float(tall.rest[:, 2].max()) > float(short.rest[:, 2].max()) + 0.1
    with pytest.raises(InputError, match="phenotype"):
        BodyModel.create({"heigth": 0.5})
