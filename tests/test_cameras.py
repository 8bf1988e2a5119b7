"""Cameras: projection, distortion, rays, the camera model and cameras.json.

Layers: smoke -> shapes -> errors -> accuracy against OpenCV / naive formulas -> gradcheck.
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import torch

from mocap.cameras import (
    apply_intrinsics,
    pixels_to_normalized,
    Camera,
    CameraSet,
    camera_centers,
    distort_normalized,
    pixel_rays,
    plucker,
    point_line_distance_plucker,
    project,
    read_cameras_json,
    triangulate_dlt,
    undistort_image,
    undistort_normalized,
    undistort_points,
    undistortion_maps,
    world_to_camera,
    write_cameras_json,
)
from mocap.errors import CalibrationError, InputError

F64 = torch.float64


# ---------------------------------------------------------------------------------------------
# helpers
def random_rotation(rng: np.random.Generator) -> np.ndarray:
    return cv2.Rodrigues(rng.normal(size=3) * 1.0)[0]


def random_camera_np(rng, distortion=True):
    """K, dist, R, t of a camera looking at the origin from ~4 m, plus points in front of it."""
    R = random_rotation(rng)
    t = np.array([0.0, 0.0, 4.0]) + rng.normal(size=3) * 0.2
    K = np.array([[rng.uniform(600, 1200), 0.0, rng.uniform(300, 340)],  # OpenCV ignores skew
                  [0, rng.uniform(600, 1200), rng.uniform(220, 260)], [0, 0, 1]])
    dist = (
        np.array([rng.uniform(-0.3, 0.1), rng.uniform(-0.05, 0.1), rng.uniform(-2e-3, 2e-3),
                  rng.uniform(-2e-3, 2e-3), rng.uniform(-0.02, 0.02)])
        if distortion else np.zeros(5)
    )
    return K, dist, R, t


def points_in_front(rng, R, t, n=50):
    """World points whose camera coordinates lie in a +-30 degree cone, 2..6 m ahead."""
    z = rng.uniform(2, 6, size=n)
    xy = rng.uniform(-0.55, 0.55, size=(n, 2)) * z[:, None]
    pc = np.c_[xy, z]
    return (pc - t) @ R  # x_world = R^T (x_cam - t)


def still_camera(name="cam", rng=None, distortion=True, width=640, height=480, fps=30.0):
    rng = rng or np.random.default_rng(0)
    K, dist, R, t = random_camera_np(rng, distortion)
    return Camera(name=name, width=width, height=height, fps=fps, K=K, dist=dist, R=R, t=t)


def moving_camera(name="mov", n=5, rng=None):
    rng = rng or np.random.default_rng(1)
    K, dist, _, _ = random_camera_np(rng)
    R = np.stack([random_rotation(rng) for _ in range(n)])
    t = rng.normal(size=(n, 3))
    return Camera(name=name, width=640, height=480, fps=25.0, K=K, dist=dist, R=R, t=t)


# ---------------------------------------------------------------------------------------------
# smoke and shapes
def test_smoke_project_identity_camera():
    K = torch.tensor([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    uv, depth = project(torch.tensor([[0.0, 0.0, 2.0], [0.2, -0.1, 1.0]]), K, torch.eye(3), torch.zeros(3))
    assert torch.allclose(uv, torch.tensor([[50.0, 40.0], [70.0, 30.0]]))
    assert torch.allclose(depth, torch.tensor([2.0, 1.0]))
    # skew is part of K: pixels_to_normalized inverts apply_intrinsics
    Ks = torch.tensor([[500.0, 3.0, 320], [0, 480.0, 240], [0, 0, 1]], dtype=F64)
    xy = torch.tensor([[0.1, -0.2], [0.3, 0.25]], dtype=F64)
    assert torch.allclose(pixels_to_normalized(apply_intrinsics(xy, Ks), Ks), xy)


def test_project_broadcasts_points_against_cameras():
    rng = np.random.default_rng(2)
    cams = [random_camera_np(rng) for _ in range(3)]
    K, dist, R, t = (torch.tensor(np.stack(x)) for x in zip(*cams))  # (C, ...)
    B, C, V = 4, 3, 7
    pts = torch.tensor(rng.normal(size=(B, 1, V, 3)))
    uv, depth = project(pts, K[None], R[None], t[None], dist[None])
    assert uv.shape == (B, C, V, 2) and depth.shape == (B, C, V)
    for c in range(C):  # each camera alone gives the same numbers
        uv_c, d_c = project(pts[:, 0], K[c], R[c], t[c], dist[c])
        assert torch.allclose(uv[:, c], uv_c) and torch.allclose(depth[:, c], d_c)
    # world_to_camera / camera_centers broadcast the same way
    assert world_to_camera(pts, R[None], t[None]).shape == (B, C, V, 3)
    assert camera_centers(R, t).shape == (C, 3)


def test_camera_centers_project_to_depth_zero():
    rng = np.random.default_rng(3)
    K, dist, R, t = (torch.tensor(x) for x in random_camera_np(rng))
    c = camera_centers(R, t)
    assert torch.allclose(world_to_camera(c[None], R, t), torch.zeros(1, 3, dtype=F64), atol=1e-12)


# ---------------------------------------------------------------------------------------------
# accuracy against OpenCV
@pytest.mark.parametrize("seed", range(5))
def test_project_matches_cv2_projectPoints(seed):
    rng = np.random.default_rng(seed)
    K, dist, R, t = random_camera_np(rng)
    X = points_in_front(rng, R, t)
    ref, _ = cv2.projectPoints(X, cv2.Rodrigues(R)[0], t, K, dist)
    uv, depth = project(*(torch.tensor(a) for a in (X, K, R, t, dist)))
    np.testing.assert_allclose(uv.numpy(), ref.reshape(-1, 2), atol=1e-7)
    assert bool((depth > 0).all())


def test_undistort_points_inverts_distortion_and_matches_cv2():
    rng = np.random.default_rng(4)
    for _ in range(3):
        K, dist, R, t = random_camera_np(rng)
        xy = torch.tensor(rng.uniform(-0.5, 0.5, size=(200, 2)))
        d = torch.tensor(dist)
        back = undistort_normalized(distort_normalized(xy, d), d)
        assert (back - xy).abs().max() < 1e-10
        # in pixels, against OpenCV's own iterative undistortion
        Kt = torch.tensor(K)
        uv = distort_normalized(xy, d) @ Kt[:2, :2].T + Kt[:2, 2]
        ours = undistort_points(uv, Kt, d)
        ref = cv2.undistortPoints(uv.numpy()[:, None], K, dist, P=K).reshape(-1, 2)
        np.testing.assert_allclose(ours.numpy(), ref, atol=1e-2)  # OpenCV stops after 5 iterations
        np.testing.assert_allclose(ours.numpy(), (xy @ Kt[:2, :2].T + Kt[:2, 2]).numpy(), atol=1e-7)


def test_triangulate_dlt_recovers_points():
    rng = np.random.default_rng(5)
    cams = [random_camera_np(rng) for _ in range(3)]
    K, dist, R, t = (torch.tensor(np.stack(x)) for x in zip(*cams))
    X = torch.tensor(rng.normal(size=(20, 3)) * 0.5)
    uv, _ = project(X[None], K, R, t, dist)  # (C, N, 2)
    Xh = triangulate_dlt(uv, K, R, t, dist)
    assert Xh.shape == (20, 3) and (Xh - X).abs().max() < 1e-8


# ---------------------------------------------------------------------------------------------
# rays and Plücker lines
def test_pixel_rays_pass_through_the_projected_points():
    rng = np.random.default_rng(6)
    K, dist, R, t = random_camera_np(rng)
    X = torch.tensor(points_in_front(rng, R, t, 30))
    K, dist, R, t = (torch.tensor(a) for a in (K, dist, R, t))
    uv, _ = project(X, K, R, t, dist)
    o, d = pixel_rays(uv, K, R, t, dist)
    assert o.shape == d.shape == (30, 3)
    assert torch.allclose(torch.linalg.vector_norm(d, dim=-1), torch.ones(30, dtype=F64))
    assert point_line_distance_plucker(X, plucker(o, d)).max() < 1e-9
    assert bool(((X - o) * d).sum(-1).gt(0).all())  # the ray points forward, towards the point


def test_plucker_distance_equals_naive_formula():
    rng = np.random.default_rng(7)
    o = torch.tensor(rng.normal(size=(10, 1, 3)))
    d = torch.tensor(rng.normal(size=(10, 1, 3)) * 3)  # not unit: plucker normalizes
    p = torch.tensor(rng.normal(size=(1, 8, 3)))
    L = plucker(o, d)
    assert L.shape == (10, 1, 6)
    dist = point_line_distance_plucker(p, L)
    assert dist.shape == (10, 8)
    du = d / d.norm(dim=-1, keepdim=True)
    v = p - o
    naive = (v - (v * du).sum(-1, keepdim=True) * du).norm(dim=-1)
    assert torch.allclose(dist, naive, atol=1e-12)


def test_gradcheck_point_line_distance():
    rng = np.random.default_rng(8)
    p = torch.tensor(rng.normal(size=(4, 3)), requires_grad=True)
    L = plucker(torch.tensor(rng.normal(size=(4, 3))), torch.tensor(rng.normal(size=(4, 3)))).detach()
    L.requires_grad_(True)
    assert torch.autograd.gradcheck(point_line_distance_plucker, (p, L))


def test_gradcheck_rays_from_pixels_and_pose():
    # the refinement differentiates the distance of model points to silhouette rays end to end
    rng = np.random.default_rng(9)
    K, dist, R, t = (torch.tensor(a) for a in random_camera_np(rng))
    uv = torch.tensor([[300.0, 200.0], [350.0, 260.0]], dtype=F64, requires_grad=True)
    tt = t.clone().requires_grad_(True)
    p = torch.tensor(rng.normal(size=(2, 3)), requires_grad=True)

    def f(uv, tt, p):
        return point_line_distance_plucker(p, plucker(*pixel_rays(uv, K, R, tt, dist)))

    assert torch.autograd.gradcheck(f, (uv, tt, p))


def test_point_line_distance_gradient_is_finite_on_the_line():
    o, d = torch.zeros(3, dtype=F64), torch.tensor([0.0, 0.0, 1.0], dtype=F64)
    p = torch.tensor([0.0, 0.0, 2.0], dtype=F64, requires_grad=True)
    point_line_distance_plucker(p, plucker(o, d)).backward()
    assert torch.isfinite(p.grad).all()


# ---------------------------------------------------------------------------------------------
# the camera model
def test_camera_pose_at_still_and_moving():
    still = still_camera()
    R, t = still.pose_at([0, 5, 9])
    assert R.shape == (3, 3, 3) and t.shape == (3, 3) and torch.equal(R[1], still.R)
    assert still.pose_at(0)[0].shape == (3, 3) and not still.is_moving and still.num_frames is None
    mov = moving_camera(n=5)
    assert mov.is_moving and mov.num_frames == 5
    R, t = mov.pose_at(torch.tensor([[4, 0]]))
    assert R.shape == (1, 2, 3, 3) and torch.equal(R[0, 0], mov.R[4]) and torch.equal(t[0, 1], mov.t[0])
    with pytest.raises(InputError, match="'mov'.*frame 5"):
        mov.pose_at([1, 5])
    with pytest.raises(InputError, match="integers"):
        mov.pose_at(torch.tensor([0.5]))


def test_camera_set_stack_shapes_and_values():
    rig = CameraSet([still_camera("a"), moving_camera("b", n=6)])
    K, R, t = rig.stack({"a": 0, "b": 3})
    assert K.shape == (2, 3, 3) and R.shape == (2, 3, 3) and t.shape == (2, 3) and K.dtype == torch.float32
    assert torch.allclose(R[1], rig["b"].R[3].float())
    K, R, t = rig.stack([[0, 1, 2, 3], [2, 3, 4, 5]], dtype=F64)  # T = 4 timeline frames per camera
    assert K.shape == (2, 3, 3) and R.shape == (4, 2, 3, 3) and t.shape == (4, 2, 3)
    assert torch.equal(R[0, 1], rig["b"].R[2])
    pts = torch.zeros(4, 1, 10, 3, dtype=F64)
    assert project(pts, K, R, t)[0].shape == (4, 2, 10, 2)
    assert rig.distortion().shape == (2, 5) and rig.image_sizes().tolist() == [[640, 480], [640, 480]]
    assert rig.names == ["a", "b"] and rig.subset(["b"]).names == ["b"]
    with pytest.raises(InputError, match="'c'"):
        rig["c"]
    with pytest.raises(InputError, match="camera 'b'"):
        rig.stack({"a": 0})
    with pytest.raises(CalibrationError, match="twice"):
        CameraSet([still_camera("a"), still_camera("a")])


def test_scaled_camera_matches_resized_pixels():
    cam = still_camera(width=640, height=480)
    half = cam.scaled(0.5)
    assert (half.width, half.height) == (320, 240)
    rng = np.random.default_rng(10)
    X = torch.tensor(points_in_front(rng, cam.R.numpy(), cam.t.numpy(), 20))
    uv, _ = cam.project(X)
    uv_half, _ = half.project(X)
    # cv2.resize maps pixel centres: u' = s (u + 0.5) - 0.5
    assert torch.allclose(uv_half, 0.5 * (uv + 0.5) - 0.5, atol=1e-9)
    with pytest.raises(InputError):
        cam.scaled(0)


def test_undistorted_camera_and_image():
    cam = still_camera(width=320, height=240)
    pin = cam.undistorted()
    assert not pin.has_distortion and torch.equal(pin.K, cam.K) and pin.undistorted() is pin
    zoom = cam.undistorted(alpha=0.0)
    newK, _ = cv2.getOptimalNewCameraMatrix(cam.K.numpy(), cam.dist.numpy(), (320, 240), 0.0, (320, 240))
    np.testing.assert_allclose(zoom.K.numpy(), newK)
    # an image whose value is its own x coordinate: after undistortion, each pixel holds the x of
    # the distorted source position it came from
    img = np.tile(np.arange(320, dtype=np.float32), (240, 1))
    out = undistort_image(img, cam)
    assert out.shape == img.shape
    assert undistortion_maps(cam)[0] is undistortion_maps(cam)[0]  # cached
    uv = torch.tensor([[160.0, 120.0], [80.0, 60.0], [250.0, 200.0]], dtype=F64)
    src = apply_distortion_pixels(uv, cam)
    got = out[uv[:, 1].long(), uv[:, 0].long()]
    np.testing.assert_allclose(got, src[:, 0].numpy(), atol=0.1)
    assert undistort_image(img, pin) is img  # nothing to do for a pinhole camera
    with pytest.raises(InputError, match="does not match"):
        undistort_image(np.zeros((10, 10)), cam)


def apply_distortion_pixels(uv, cam):
    K = cam.K
    xy = torch.stack([(uv[:, 0] - K[0, 2] - K[0, 1] * (uv[:, 1] - K[1, 2]) / K[1, 1]) / K[0, 0],
                      (uv[:, 1] - K[1, 2]) / K[1, 1]], -1)
    xd = distort_normalized(xy, cam.dist)
    return xd @ K[:2, :2].T + K[:2, 2]


def test_camera_validation_errors():
    base = dict(name="c", width=640, height=480, fps=30.0, K=np.diag([500.0, 500.0, 1.0]),
                dist=np.zeros(5), R=np.eye(3), t=np.zeros(3))
    bad = {
        "K": np.diag([0.0, 500.0, 1.0]),
        "R": np.diag([1.0, 1.0, -1.0]),
        "t": np.zeros(2),
        "dist": np.zeros(4),
        "width": -3,
        "fps": float("nan"),
    }
    for field, value in bad.items():
        with pytest.raises(CalibrationError, match=f"camera 'c'.*'{field}'"):
            Camera(**{**base, field: value})


# ---------------------------------------------------------------------------------------------
# cameras.json
def test_cameras_json_round_trip_still_and_moving(tmp_path):
    rig = CameraSet([still_camera("left"), moving_camera("hand", n=4)])
    path = write_cameras_json(tmp_path / "take" / "cameras.json", rig)
    data = json.loads(path.read_text())
    assert data["units"] == "m" and data["up"] == [0.0, 0.0, 1.0]
    assert set(data["cameras"]["left"]) == {"width", "height", "fps", "K", "dist", "R", "t"}
    assert set(data["cameras"]["hand"]) == {"width", "height", "fps", "K", "dist", "frames"}
    assert len(data["cameras"]["hand"]["frames"]) == 4
    back = read_cameras_json(path)
    assert back.names == rig.names
    for a, b in zip(rig, back):
        assert (a.width, a.height, a.fps) == (b.width, b.height, b.fps)
        for field in ("K", "dist", "R", "t"):
            assert torch.allclose(getattr(a, field), getattr(b, field), atol=1e-14, rtol=0), field


def _valid_json() -> dict:
    return {
        "units": "m",
        "up": [0, 0, 1],
        "cameras": {
            "cam1": {"width": 640, "height": 480, "fps": 30, "K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]],
                     "dist": [0, 0, 0, 0, 0], "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 3]},
            "cam2": {"width": 640, "height": 480, "fps": 30, "K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]],
                     "dist": [0, 0, 0, 0, 0],
                     "frames": [{"R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 3]}] * 3},
        },
    }


def _set(d, keys, value):
    for k in keys[:-1]:
        d = d[k]
    if value is _DELETE:
        del d[keys[-1]]
    else:
        d[keys[-1]] = value


_DELETE = object()
MALFORMED = [
    # (path into the JSON, new value, text the message must contain)
    (("cameras", "cam1", "K"), _DELETE, r"camera 'cam1': missing field 'K'"),
    (("cameras", "cam1", "fps"), _DELETE, r"camera 'cam1': missing field 'fps'"),
    (("cameras", "cam1", "R"), _DELETE, r"camera 'cam1': missing field 'R'"),
    (("cameras", "cam1", "t"), [0, float("nan"), 3], r"camera 'cam1': field 't' contains NaN"),
    (("cameras", "cam1", "K"), [[500, 0, 320], [0, float("inf"), 240], [0, 0, 1]],
     r"'cam1': field 'K' contains NaN or inf"),
    (("cameras", "cam1", "K"), [[0, 0, 320], [0, 500, 240], [0, 0, 1]], r"'cam1': field 'K' is singular"),
    (("cameras", "cam1", "K"), [[-500, 0, 320], [0, 500, 240], [0, 0, 1]], r"'cam1': field 'K'.*non-positive focal"),
    (("cameras", "cam1", "K"), [[500, 0, 320], [0, 500, 240], [0, 0, 0]], r"'cam1': field 'K' must be upper"),
    (("cameras", "cam1", "K"), [[500, 0, 320], [0, 500, 240]], r"'cam1': field 'K' must have shape 3x3, got 2x3"),
    (("cameras", "cam1", "R"), [[2, 0, 0], [0, 1, 0], [0, 0, 1]], r"'cam1': field 'R' is not a rotation"),
    (("cameras", "cam1", "R"), [[1, 0, 0], [0, 1, 0], [0, 0, -1]], r"'cam1': field 'R' is not a rotation.*det = -1"),
    (("cameras", "cam1", "R"), [[1, 0], [0, 1, 0], [0, 0, 1]], r"'cam1': field 'R' must be an array of numbers"),
    (("cameras", "cam1", "t"), [0, 3], r"'cam1': field 't' must have shape 3, got 2"),
    (("cameras", "cam1", "dist"), [0, 0, 0], r"'cam1': field 'dist' must have shape 5, got 3"),
    (("cameras", "cam1", "width"), -640, r"'cam1': field 'width' must be a positive integer"),
    (("cameras", "cam1", "height"), 480.5, r"'cam1': field 'height' must be a positive integer"),
    (("cameras", "cam1", "fps"), "fast", r"'cam1': field 'fps' must be a positive number"),
    (("cameras", "cam1", "frames"), [], r"'cam1': give either 'R' and 't'"),
    (("cameras", "cam2", "frames"), [], r"'cam2': field 'frames' must be a non-empty list"),
    (("cameras", "cam2", "frames"), [{"R": np.eye(3).tolist(), "t": [0, 0, 1]}, {"R": np.eye(3).tolist()}],
     r"'cam2': missing field 'frames\[1\].t'"),
    (("cameras", "cam2", "frames"),
     [{"R": np.eye(3).tolist(), "t": [0, 0, 1]}, {"R": (np.eye(3) * 1.1).tolist(), "t": [0, 0, 1]}],
     r"'cam2': field 'frames\[1\].R' is not a rotation"),
    (("cameras",), {}, r"field 'cameras' must be a non-empty object"),
    (("cameras",), _DELETE, r"missing field 'cameras'"),
    (("units",), "furlong", r"field 'units'"),
    (("up",), [0, 0], r"field 'up' must have shape 3"),
]


@pytest.mark.parametrize("keys,value,message", MALFORMED, ids=[m[2][:40] for m in MALFORMED])
def test_malformed_cameras_json_raises_one_line_error(tmp_path, keys, value, message):
    data = _valid_json()
    _set(data, keys, value)
    path = tmp_path / "cameras.json"
    path.write_text(json.dumps(data))  # Python's json writes NaN/Infinity, which it reads back
    with pytest.raises(CalibrationError, match=message) as err:
        read_cameras_json(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_unreadable_cameras_json(tmp_path):
    path = tmp_path / "cameras.json"
    path.write_text('{"cameras": {"a": ')
    with pytest.raises(CalibrationError, match="not valid JSON"):
        read_cameras_json(path)
    with pytest.raises(CalibrationError, match="not found"):
        read_cameras_json(tmp_path / "missing.json")
    path.write_text("[1, 2]")
    with pytest.raises(CalibrationError, match="top level"):
        read_cameras_json(path)


def test_cameras_json_units_and_valid_file(tmp_path):
    data = _valid_json()
    data["units"] = "mm"
    data["cameras"]["cam1"]["t"] = [0, 0, 3000]
    path = tmp_path / "cameras.json"
    path.write_text(json.dumps(data))
    rig = read_cameras_json(path)
    assert torch.allclose(rig["cam1"].t, torch.tensor([0, 0, 3.0], dtype=F64))
    assert rig["cam2"].is_moving and rig["cam2"].num_frames == 3
    assert math.isclose(rig["cam1"].fps, 30.0)
