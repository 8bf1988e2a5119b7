"""Still cameras from the actor's keypoints (``mocap.calibrate.people``, ``mocap calibrate --method people``).

Layers: the batched DLT against a plain per-point reference; recovery of a synthetic 4-camera rig
(focal, rotation, position after a similarity) from noisy keypoints with dropouts and left/right-swap
outliers; the body-derived world frame (up, scale, ground); bad input; and, when the shared data is
there, the command on the real pose2sim-single videos against their Qualisys calibration.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mocap.calibrate.benchmark import umeyama
from mocap.calibrate.people import (
    NOSE_ANKLE_FRACTION,
    _intrinsics,
    _project,
    calibrate_from_keypoints,
    people_world,
    triangulate,
)
from mocap.errors import CalibrationError

# COCO-17 of a 1.70 m person standing at the origin, facing +y (metres; z up): nose at
# NOSE_ANKLE_FRACTION * H above the ankles, ankles 0.04 H above the ground
H = 1.70
_ANKLE_Z = 0.04 * H
_BODY = np.array([
    [0.00, 0.08, _ANKLE_Z + NOSE_ANKLE_FRACTION * H],  # nose
    [0.03, 0.06, 1.57], [-0.03, 0.06, 1.57], [0.07, 0.0, 1.55], [-0.07, 0.0, 1.55],  # eyes, ears
    [0.19, 0.0, 1.40], [-0.19, 0.0, 1.40], [0.24, 0.02, 1.10], [-0.24, 0.02, 1.10],  # shoulders, elbows
    [0.25, 0.06, 0.85], [-0.25, 0.06, 0.85], [0.10, 0.0, 0.92], [-0.10, 0.0, 0.92],  # wrists, hips
    [0.10, 0.03, 0.50], [-0.10, 0.03, 0.50], [0.10, 0.0, _ANKLE_Z], [-0.10, 0.0, _ANKLE_Z],  # knees, ankles
])


def _look(C, target):
    z = target - C
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ C


def _scene(frames=40, cameras=4, noise_px=1.0, seed=0):
    """A walking body seen by still cameras around it. -> points (F, 17, 3), cams {name: (K, R, t, size)}, uv, conf."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, frames)
    path = np.stack([1.2 * (s - 0.5), 0.4 * np.sin(3 * s), np.zeros(frames)], 1)
    swing = np.zeros((frames, 17, 3))
    swing[:, [9, 13, 15], 1] = 0.25 * np.sin(8 * s)[:, None]  # left wrist, knee, ankle
    swing[:, [10, 14, 16], 1] = -0.25 * np.sin(8 * s)[:, None]
    X = _BODY[None] + path[:, None] + swing + rng.normal(0, 0.01, (frames, 17, 3))
    cams = {}
    for i, ang in enumerate(np.linspace(20, 380, cameras, endpoint=False)):
        a = np.radians(ang)
        C = np.array([3.4 * np.cos(a), 3.4 * np.sin(a), 1.2 + 0.1 * i])
        R, t = _look(C, np.array([0.0, 0.0, 0.9]))
        size = (540, 960)
        cams[f"c{i}"] = (_intrinsics(0.9 * 960 * (1 + 0.04 * i), size), R, t, size)
    uv, conf = {}, {}
    for n, (K, R, t, size) in cams.items():
        p, _ = _project(K, R, t, X.reshape(-1, 3))
        p = p.reshape(frames, 17, 2) + rng.normal(0, noise_px, (frames, 17, 2))
        c = rng.uniform(0.6, 1.0, (frames, 17))
        c[rng.random((frames, 17)) < 0.1] = 0.0  # not detected
        swap = rng.random(frames) < 0.05  # the detector's left/right swaps
        p[swap] = p[swap][:, [0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15]]
        uv[n], conf[n] = p, c
    return X, cams, uv, conf


def _reference_triangulate(P, uv, w):
    out = np.full((len(uv), 3), np.nan)
    for m in range(len(uv)):
        rows = []
        for c in range(len(P)):
            if w[m, c] > 0:
                for k in range(2):
                    r = uv[m, c, k] * P[c, 2] - P[c, k]
                    rows.append(w[m, c] * r / np.linalg.norm(r))
        if len(rows) >= 4:
            X = np.linalg.svd(np.array(rows))[2][-1]
            out[m] = X[:3] / X[3]
    return out


def test_triangulate_matches_reference_and_recovers_points():
    X, cams, uv, conf = _scene(frames=5, noise_px=0.0)
    P = np.stack([K @ np.hstack([R, t[:, None]]) for K, R, t, _ in cams.values()])
    U = np.stack([uv[n] for n in cams], 2).reshape(-1, len(cams), 2)
    Wt = np.stack([conf[n] for n in cams], 2).reshape(-1, len(cams))
    Wt[3, 1:] = 0.0  # one view only: no point
    fast = triangulate(P, U, Wt)
    ref = _reference_triangulate(P, U, Wt)
    assert fast.shape == (U.shape[0], 3)
    assert np.isnan(fast[3]).all() and np.isnan(ref[3]).all()
    ok = np.isfinite(ref).all(1)
    np.testing.assert_allclose(fast[ok], ref[ok], atol=1e-9)


@pytest.fixture(scope="module")
def solved():
    X, cams, uv, conf = _scene()
    return cams, conf, calibrate_from_keypoints(uv, conf, {n: c[3] for n, c in cams.items()})


def test_recovers_a_four_camera_rig(solved):
    cams, conf, cal = solved
    Ce = np.stack([-cal.R[n].T @ cal.t[n] for n in cams])
    Ct = np.stack([-R.T @ t for _, R, t, _ in cams.values()])
    Q, s, o = umeyama(Ce, Ct)
    pos = np.linalg.norm(s * Ce @ Q.T + o - Ct, axis=1)
    assert pos.max() < 0.02 * 3.4, pos  # under 2 % of the camera distance
    for n, (K, R, _, _) in cams.items():
        dR = cal.R[n] @ Q.T @ R.T
        angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
        assert angle < 0.5, (n, angle)
        assert abs(cal.K[n][0, 0] / K[0, 0] - 1) < 0.03, n
        assert cal.residual_px[n] < 2.5
    # the swapped detections were dropped as outliers: fewer observations kept than given
    given = sum(int((conf[n] >= 0.5).sum()) for n in cams)
    assert sum(cal.observations.values()) < given


def test_world_from_the_body(solved):
    _, _, cal = solved
    sim = people_world(cal, actor_height=H)
    Y = sim.apply_points(cal.points)  # (F, 17, 3) in the new world
    legs = np.nanmean((Y[:, 11] + Y[:, 12]) / 2 - (Y[:, 15] + Y[:, 16]) / 2, axis=0)
    tilt = np.degrees(np.arccos(legs[2] / np.linalg.norm(legs)))
    assert tilt < 2.0
    assert abs(sim.notes["actor_height_m"] - H) < 1e-9
    nose = np.nanmedian(Y[:, 0, 2])  # the given stature fixes the metric scale
    assert abs(nose - (_ANKLE_Z + NOSE_ANKLE_FRACTION * H)) < 0.05
    assert abs(np.nanmedian(Y[:, [15, 16], 2]) - _ANKLE_Z) < 0.05  # ground under the ankles
    assert np.linalg.norm(np.nanmedian(Y[:, [15, 16], :2].reshape(-1, 2), axis=0)) < 0.3  # origin under the actor


def test_bad_input():
    X, cams, uv, conf = _scene(frames=10)
    sizes = {n: c[3] for n, c in cams.items()}
    with pytest.raises(CalibrationError, match="at least two cameras"):
        calibrate_from_keypoints({"c0": uv["c0"]}, {"c0": conf["c0"]}, {"c0": sizes["c0"]})
    with pytest.raises(CalibrationError, match="camera 'c1'"):
        calibrate_from_keypoints({"c0": uv["c0"], "c1": uv["c1"][:5]}, {"c0": conf["c0"], "c1": conf["c1"][:5]}, sizes)
    few = {n: np.zeros_like(c) for n, c in conf.items()}
    with pytest.raises(CalibrationError, match="too few keypoints together"):
        calibrate_from_keypoints(uv, few, sizes)


P2S = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real" / "pose2sim-single"


@pytest.mark.skipif(not (P2S / "Calib.qca.txt").is_file(), reason="shared pose2sim-single data not present")
def test_command_on_real_lab_videos(tmp_path, capsys):
    pytest.importorskip("mediapipe")
    from mocap.calibrate.benchmark import compare_calibrations
    from mocap.calibrate.convert import import_take_calibration
    from mocap.cameras import read_cameras_json
    from mocap.cli import main

    take = tmp_path / "take"
    (take / "videos").mkdir(parents=True)
    for c in ("cam01", "cam02", "cam03", "cam04"):
        (take / "videos" / f"{c}.mp4").symlink_to((P2S / f"{c}.mp4").resolve())
    assert main(["calibrate", str(take), "--method", "people", "--max-frames", "40", "--quiet"]) == 0
    assert "still cameras from the actor's keypoints" in capsys.readouterr().out
    est = read_cameras_json(take / "cameras.json")
    truth = import_take_calibration(take, P2S / "Calib.qca.txt", out=tmp_path / "qualisys.json")
    report = json.loads((take / "calibration_report.json").read_text())
    assert report["timeline_frames"] == 40
    m = compare_calibrations(est, truth, actor_distance=3.36)
    # measured (100 frames): 1.6 deg mean rotation, 4.6 cm (1.4 %); bounds leave room for 40 frames
    assert m["rotation_deg"]["mean"] < 3.0, m["rotation_deg"]
    assert m["position_pct"]["max"] < 5.0, m["position_pct"]
