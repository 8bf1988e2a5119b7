"""Held-out-view metrics (mocap.evaluate.heldout) on synthetic inputs."""

import numpy as np

from mocap.cameras import Camera
from mocap.evaluate.heldout import (
    bbox_height,
    keypoint_errors,
    project_points,
    render_mask,
    silhouette_iou,
    summarize,
)


def _camera(w=160, h=120):
    K = np.array([[100.0, 0, (w - 1) / 2], [0, 100.0, (h - 1) / 2], [0, 0, 1]])
    return Camera("c", w, h, 30.0, K, None, np.eye(3), np.zeros(3))


def _cube(centre, half):
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * half + centre
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def test_perfect_keypoints_give_zero_and_full_pck():
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 100, (17, 2))
    r = keypoint_errors(uv, uv.copy(), np.ones(17), height=100.0)
    assert r["median_px"] == 0.0 and r["pck"] == 1.0 and r["n"] == 17


def test_shift_gives_the_shift_and_pck_threshold():
    uv = np.zeros((17, 2))
    shifted = uv + [3.0, 4.0]  # 5 px
    r = keypoint_errors(shifted, uv, np.ones(17), height=200.0)  # threshold 10 px
    assert abs(r["median_px"] - 5.0) < 1e-9 and r["pck"] == 1.0
    assert abs(r["du_px"] - 3.0) < 1e-9 and abs(r["dv_px"] - 4.0) < 1e-9
    r = keypoint_errors(shifted, uv, np.ones(17), height=80.0)  # threshold 4 px
    assert r["pck"] == 0.0


def test_low_confidence_and_missing_keypoints_are_left_out():
    uv = np.zeros((17, 2))
    pred = uv.copy()
    pred[:5] += 50.0
    conf = np.ones(17)
    conf[:5] = 0.1
    r = keypoint_errors(pred, uv, conf, height=100.0)
    assert r["n"] == 12 and r["median_px"] == 0.0
    r = keypoint_errors(pred, uv, np.zeros(17), height=100.0)
    assert r["n"] == 0 and np.isnan(r["median_px"])


def test_projection_of_points_on_the_axis_is_the_principal_point():
    cam = _camera()
    uv, ok = project_points(cam, np.array([[0.0, 0, 2.0], [0, 0, -1.0]]))
    assert np.allclose(uv[0], [79.5, 59.5]) and ok.tolist() == [True, False]


def test_iou_and_rendered_mask():
    a = np.zeros((10, 10), bool)
    a[:, :5] = True
    assert silhouette_iou(a, a.astype(np.float32)) == 1.0
    assert abs(silhouette_iou(a, ~a) - 0.0) < 1e-12
    b = np.zeros((10, 10), np.float32)
    b[:, :] = 0.9
    assert abs(silhouette_iou(a, b) - 0.5) < 1e-12
    cam = _camera()
    v, f = _cube(np.array([0.0, 0.0, 4.0]), 0.5)  # 0.5 m half side at 3.5-4.5 m: ~25 px square
    m = render_mask(cam, v, f)
    assert m.shape == (120, 160) and m[60, 80] and not m[0, 0]
    # the same mask shifted by its own width has IoU 0 with itself
    assert silhouette_iou(m, np.roll(m, 40, axis=1)) == 0.0
    assert 20 <= bbox_height(m.astype(np.float32)) <= 32


def test_summarize_skips_nan():
    s = summarize([{"median_px": 1.0, "pck": 1.0, "iou": 0.5}, {"median_px": float("nan"), "pck": 0.0, "iou": 0.7}])
    assert s["mean_median_px"] == 1.0 and s["mean_pck"] == 0.5 and abs(s["mean_iou"] - 0.6) < 1e-12
    assert s["frames"] == 2
