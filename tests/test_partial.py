"""The static-part shortcut of a limb stage renders exactly what a full rendering does."""

import torch

import renderers
from mocap.body import dof_index
from mocap.track.partial import PartRasterizer


def cameras():
    K = torch.tensor([[[300.0, 0, 160], [0, 300.0, 90], [0, 0, 1]]] * 2)
    R = torch.tensor([[[1.0, 0, 0], [0, 0, -1], [0, 1, 0]], [[0.0, 1, 0], [0, 0, -1], [-1, 0, 0]]])
    t = torch.tensor([[0.0, 0.9, 3.5], [0.0, 0.9, 3.5]])
    return K, R, t, torch.tensor([[100, 0], [100, 0]]), (180, 120)


def test_limb_stage_equals_full_render(body):
    K, R, t, origin, size = cameras()
    base = body.rest_pose(1)[0]
    poses = base.repeat(6, 1)
    g = torch.Generator().manual_seed(0)
    for name in ["l_shoulder_flex", "l_shoulder_abd", "l_elbow_flex"]:
        poses[1:, dof_index(name)] += torch.randn(5, generator=g) * 0.5
    part = PartRasterizer(body)
    part.set_batch(poses)
    assert part._moving_faces is not None and 0 < int(part._moving_faces.sum()) < len(body.faces) // 3
    verts = body.vertices(poses)
    got = part(verts, body.faces, K, R, t, origin, size, 2)
    want = renderers.rasterize(verts, body.faces, K, R, t, origin, size=size, stride=2)
    assert torch.equal(got.face_idx, want.face_idx)
    assert torch.allclose(got.depth[got.face_idx >= 0], want.depth[want.face_idx >= 0])


def test_global_stage_renders_in_full(body):
    poses = body.rest_pose(3)
    poses[1:, 0] += 0.1
    part = PartRasterizer(body)
    part.set_batch(poses)
    assert part._moving_faces is None
