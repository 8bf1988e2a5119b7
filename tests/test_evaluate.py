"""Marker error (the paper's definition), MPJPE, evaluate() and the ``mocap eval`` verb."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from mocap.cli import main as cli_main
from mocap.errors import InputError
from mocap.evaluate import closest_points, evaluate, marker_error, mpjpe
from mocap.results.motion_npz import save_npz_atomic


# ----------------------------------------------------------------------------- plain references
def _closest_on_segment(p, a, b):
    ab = b - a
    s = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-300), 0.0, 1.0)
    return a + s * ab


def _closest_on_triangle_ref(p, a, b, c):
    """Plane projection if inside, else the nearest of the three edges (a different method)."""
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n)
    q = p - np.dot(p - a, n) * n
    # inside test by same-side signs of the sub-triangle normals
    signs = [np.dot(np.cross(v1 - v0, q - v0), n) for v0, v1 in ((a, b), (b, c), (c, a))]
    if all(s >= 0 for s in signs):
        return q
    cands = [_closest_on_segment(p, a, b), _closest_on_segment(p, b, c), _closest_on_segment(p, c, a)]
    return min(cands, key=lambda x: np.linalg.norm(p - x))


def _nearest_ref(p, verts, faces):
    best, best_d, best_f = None, np.inf, -1
    for f, (i, j, k) in enumerate(faces):
        q = _closest_on_triangle_ref(p, verts[i], verts[j], verts[k])
        d = np.linalg.norm(p - q)
        if d < best_d:
            best, best_d, best_f = q, d, f
    return best, best_d, best_f


def _bary_ref(q, a, b, c):
    """Barycentric of a point q on triangle (a, b, c) by least squares."""
    A = np.stack([b - a, c - a], 1)
    vw = np.linalg.lstsq(A, q - a, rcond=None)[0]
    return np.array([1 - vw.sum(), vw[0], vw[1]])


def marker_error_ref(gt, verts, faces):
    """The paper's marker error with plain loops (cm)."""
    T, M, _ = gt.shape
    tie = []
    for m in range(M):
        q, _, f = _nearest_ref(gt[0, m], verts[0], faces)
        a, b, c = verts[0][faces[f]]
        tie.append((f, _bary_ref(q, a, b, c)))
    out = np.zeros(T)
    for t in range(T):
        ds = []
        for m, (f, w) in enumerate(tie):
            p = w @ verts[t][faces[f]]
            ds.append(np.linalg.norm(gt[t, m] - p))
        out[t] = 100.0 * np.mean(ds)
    return out


# ----------------------------------------------------------------------------- fixtures
def _blob(subdivisions=1, seed=0):
    """A bumpy closed mesh (icosphere with noisy radii)."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.3)
    rng = np.random.default_rng(seed)
    v = np.asarray(s.vertices) * rng.uniform(0.8, 1.2, (len(s.vertices), 1))
    return v, np.asarray(s.faces, dtype=np.int64)


def _rot(axis, angle):
    return trimesh.transformations.rotation_matrix(angle, axis)[:3, :3]


def _plane(n=6, size=1.0):
    """A flat square grid in z = 0: vertices (n*n, 3), faces."""
    xs = np.linspace(0, size, n)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    v = np.stack([X.ravel(), Y.ravel(), np.zeros(n * n)], 1)
    f = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
            f += [(a, b, c), (a, c, d)]
    return v, np.array(f, dtype=np.int64)


# ----------------------------------------------------------------------------- closest point
def test_closest_points_match_the_loop_reference():
    verts, faces = _blob()
    rng = np.random.default_rng(1)
    # near the surface, far outside, inside, and exactly on corners
    pts = np.concatenate([
        verts[rng.choice(len(verts), 5)] * rng.uniform(0.9, 1.1, (5, 1)),
        rng.normal(0, 0.6, (10, 3)),
        rng.normal(0, 0.05, (3, 3)),
        verts[:2],
    ])
    sp = closest_points(torch.from_numpy(pts), torch.from_numpy(verts), torch.from_numpy(faces))
    q = (sp.bary[..., None] * torch.from_numpy(verts)[torch.from_numpy(faces)[sp.face]]).sum(1).numpy()
    for i, p in enumerate(pts):
        q_ref, d_ref, _ = _nearest_ref(p, verts, faces)
        assert sp.distance[i].item() == pytest.approx(d_ref, abs=1e-10)
        assert np.linalg.norm(q[i] - q_ref) < 1e-7 or abs(np.linalg.norm(p - q[i]) - d_ref) < 1e-10
    assert (sp.bary >= -1e-12).all() and torch.allclose(sp.bary.sum(1), torch.ones(len(pts), dtype=sp.bary.dtype))


def test_closest_points_chunking_gives_the_same_answer():
    verts, faces = _blob(seed=3)
    pts = torch.from_numpy(np.random.default_rng(2).normal(0, 0.4, (30, 3)))
    a = closest_points(pts, torch.from_numpy(verts), torch.from_numpy(faces))
    b = closest_points(pts, torch.from_numpy(verts), torch.from_numpy(faces), max_pairs=len(faces) * 7)
    assert torch.equal(a.face, b.face) and torch.allclose(a.distance, b.distance)


# ----------------------------------------------------------------------------- marker error
def test_marker_error_matches_the_loop_reference():
    verts0, faces = _blob(seed=4)
    rng = np.random.default_rng(5)
    T, M = 5, 12
    # an animated tracked mesh: rigid motion + non-rigid noise per frame
    verts = np.stack([
        verts0 @ _rot([0, 0, 1], 0.2 * t).T + [0.05 * t, 0, 0] + rng.normal(0, 0.01, verts0.shape)
        for t in range(T)
    ])
    base = verts0[rng.choice(len(verts0), M)] * rng.uniform(0.9, 1.1, (M, 1))
    gt = np.stack([base @ _rot([0, 0, 1], 0.21 * t).T + [0.05 * t, 0.01 * t, 0] for t in range(T)])
    fast = marker_error(gt, verts, faces)
    ref = marker_error_ref(gt, verts, faces)
    assert fast.shape == (T,)
    np.testing.assert_allclose(fast, ref, rtol=1e-7, atol=1e-8)


def test_rigid_offset_of_2cm_gives_2cm():
    # A flat mesh shifted 2 cm along its normal: every marker is 2 cm from its tie at every frame.
    v, f = _plane()
    rng = np.random.default_rng(6)
    T, M = 4, 10
    markers = np.concatenate([rng.uniform(0.1, 0.9, (M, 2)), np.zeros((M, 1))], 1)
    gt = np.broadcast_to(markers, (T, M, 3)).copy()
    tracked = np.broadcast_to(v + [0, 0, 0.02], (T,) + v.shape).copy()
    np.testing.assert_allclose(marker_error(gt, tracked, f), 2.0, atol=1e-9)

    # A closed mesh exact at frame 0 and then off by 2 cm in any direction: 0, then 2 cm.
    v, f = _blob(seed=7)
    sp_faces = rng.choice(len(f), M)
    w = rng.dirichlet(np.ones(3), M)
    on_surface = np.einsum("mk,mki->mi", w, v[f[sp_faces]])  # markers on the gt surface
    gt = np.stack([on_surface + [0.01 * t, 0, 0] for t in range(T)])
    direction = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    tracked = np.stack([v + [0.01 * t, 0, 0] + (0.02 * direction if t else 0) for t in range(T)])
    err = marker_error(gt, tracked, f)
    np.testing.assert_allclose(err, [0, 2, 2, 2], atol=1e-9)


def test_tie_is_fixed_at_the_first_frame():
    # The tracked plane slides 3 cm sideways after frame 0 while the markers stay: each marker
    # keeps its frame-0 surface point, so the error is 3 cm, not the 0 cm of a nearest-point
    # distance (the marker still lies on the plane).
    v, f = _plane()
    rng = np.random.default_rng(8)
    M = 8
    markers = np.concatenate([rng.uniform(0.2, 0.8, (M, 2)), np.zeros((M, 1))], 1)
    gt = np.broadcast_to(markers, (3, M, 3)).copy()
    tracked = np.stack([v, v + [0.03, 0, 0], v + [0.0, 0.05, 0]])
    np.testing.assert_allclose(marker_error(gt, tracked, f), [0, 3, 5], atol=1e-9)


def test_marker_error_skips_unseen_markers_and_rejects_bad_shapes():
    v, f = _plane()
    gt = np.zeros((2, 3, 3)) + [0.5, 0.5, 0.01]
    gt[1, 2] = np.nan
    tracked = np.stack([v, v])
    np.testing.assert_allclose(marker_error(gt, tracked, f), [1.0, 1.0], atol=1e-9)
    with pytest.raises(InputError, match="frames"):
        marker_error(gt, tracked[:1], f)
    with pytest.raises(InputError, match="shape"):
        marker_error(gt[..., :2], tracked, f)


# ----------------------------------------------------------------------------- MPJPE
def test_mpjpe_in_cm_and_by_name():
    rng = np.random.default_rng(9)
    gt = rng.normal(0, 1, (4, 17, 3))
    tracked = gt + [0.03, 0.04, 0.0]  # 5 cm everywhere
    np.testing.assert_allclose(mpjpe(gt, tracked), 5.0)
    # root-relative removes a global translation entirely
    names = [f"j{i}" for i in range(17)]
    np.testing.assert_allclose(mpjpe(gt, tracked, names, names, center=("j0", "j1")), 0.0, atol=1e-12)
    # comparable joints by name: different sets and orders
    other = tracked[:, ::-1][:, :10].copy()
    other_names = names[::-1][:10]
    other[:, 0] += [0.1, 0, 0]  # j16 is 10 cm off in x, plus the 5 cm offset: |(13, 4, 0)| cm
    per = mpjpe(gt, other, names, other_names)
    expected = (9 * 5.0 + np.hypot(13.0, 4.0)) / 10
    np.testing.assert_allclose(per, expected)
    with pytest.raises(InputError, match="in common"):
        mpjpe(gt, tracked, names, [f"x{i}" for i in range(17)])
    with pytest.raises(InputError, match="frames"):
        mpjpe(gt, tracked[:2])


# ----------------------------------------------------------------------------- evaluate()
def _make_pair(tmp_path, lost_frame=None):
    """A take with gt of 8 frames and a result covering timeline frames 2..5."""
    v, f = _blob(seed=10)
    T_gt, M = 8, 6
    rng = np.random.default_rng(11)
    move = lambda t: np.array([0.02 * t, 0.0, 0.0])  # noqa: E731
    gt_verts = np.stack([v + move(t) for t in range(T_gt)])
    faces_m = rng.choice(len(f), M)
    w = rng.dirichlet(np.ones(3), M)
    markers = np.stack([np.einsum("mk,mki->mi", w, gt_verts[t][f[faces_m]]) for t in range(T_gt)])
    kps = rng.normal(0, 0.3, (T_gt, 17, 3))
    jn = np.array(["pelvis", "neck", "head"])
    joints = rng.normal(0, 0.3, (T_gt, 3, 3))
    take = tmp_path / "take"
    (take / "gt").mkdir(parents=True)
    np.savez(take / "gt" / "markers.npz", positions=markers.astype(np.float32),
             face=f[faces_m], bary=w, frame_index=np.arange(T_gt))
    np.savez(take / "gt" / "motion.npz", frame_index=np.arange(T_gt), keypoints_coco17=kps,
             joints=joints, joint_names=jn, vertices=gt_verts, faces=f)

    frames = np.arange(2, 6)
    res_verts = gt_verts[frames].copy()
    res_verts[1:] += [0.0, 0.02, 0.0]  # 2 cm off after the first scored frame
    if lost_frame is not None:
        res_verts[lost_frame - 2] += [0.0, 0.0, 0.15]
    out = tmp_path / "out"
    T = len(frames)
    save_npz_atomic(out / "motion.npz", {
        "pose": np.zeros((T, 39), np.float32), "dof_names": np.array([f"d{i}" for i in range(39)]),
        "frame_index": frames, "joints": joints[frames][:, [2, 0, 1]] + [0.0, 0.0, 0.01],
        "joint_names": np.array(["head", "pelvis", "l_knee"]),
        "keypoints_coco17": kps[frames] + [0.03, 0.0, 0.04],
        "vertices": res_verts.astype(np.float16), "faces": f.astype(np.int32),
        "shape": np.array(json.dumps({"phenotype": {}})), "uncertainty": np.zeros((T, 39), np.float32),
    })
    return out, take


def test_evaluate_writes_metrics_and_plot(tmp_path):
    out, take = _make_pair(tmp_path, lost_frame=4)
    m = evaluate(out, take)
    saved = json.loads((out / "metrics.json").read_text())
    assert saved == m
    assert m["frames"] == 4 and m["first_frame"] == 2 and m["last_frame"] == 5
    me = m["marker_error_cm"]
    assert set(me) >= {"mean", "median", "max", "per_frame"} and len(me["per_frame"]) == 4
    # float16 vertices round to ~0.1 mm at this scale
    np.testing.assert_allclose(me["per_frame"][0], 0.0, atol=0.05)
    np.testing.assert_allclose([me["per_frame"][i] for i in (1, 3)], 2.0, atol=0.05)
    assert me["per_frame"][2] == pytest.approx(np.hypot(2.0, 15.0), abs=0.05)
    assert m["lost_frames"] == 1 and m["lost_frame_list"] == [4]
    np.testing.assert_allclose(m["mpjpe_cm"]["mean"], 5.0, atol=1e-5)
    np.testing.assert_allclose(m["mpjpe_root_relative_cm"]["mean"], 0.0, atol=1e-5)
    assert m["joint_mpjpe_cm"]["joints"] == ["pelvis", "head"]
    np.testing.assert_allclose(m["joint_mpjpe_cm"]["mean"], 1.0, atol=1e-5)
    png = (out / "marker_error.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000


def test_evaluate_rejects_frames_outside_the_ground_truth(tmp_path):
    out, take = _make_pair(tmp_path)
    with np.load(take / "gt" / "markers.npz") as d:
        arrays = dict(d)
    arrays["positions"] = arrays["positions"][:4]
    arrays["frame_index"] = arrays["frame_index"][:4]
    np.savez(take / "gt" / "markers.npz", **arrays)
    with pytest.raises(InputError, match="no frame 4 of the result"):
        evaluate(out, take)


def test_eval_cli_prints_a_summary(tmp_path, capsys):
    out, take = _make_pair(tmp_path)
    assert cli_main(["eval", str(out), "--gt", str(take)]) == 0
    text = capsys.readouterr().out
    assert "marker error" in text and "MPJPE" in text and "lost frames" in text
    assert (out / "metrics.json").is_file()


@pytest.mark.parametrize("broken", ["no_result", "no_gt", "no_markers", "missing_key"])
def test_eval_cli_bad_input_exits_nonzero_with_one_line(tmp_path, capsys, broken):
    out, take = _make_pair(tmp_path)
    if broken == "no_result":
        (out / "motion.npz").unlink()
    elif broken == "no_gt":
        take = tmp_path / "elsewhere"
    elif broken == "no_markers":
        (take / "gt" / "markers.npz").unlink()
    else:
        with np.load(out / "motion.npz") as d:
            arrays = {k: d[k] for k in d.files if k != "vertices"}
        save_npz_atomic(out / "motion.npz", arrays)
    code = cli_main(["eval", str(out), "--gt", str(take)])
    err = capsys.readouterr().err.strip()
    assert code != 0 and err.startswith("mocap eval: error:") and "\n" not in err


# ----------------------------------------------------------------------------- alignment by the cameras
def _similar_cameras(src: Path, dst: Path, Q: np.ndarray, s: float, o: np.ndarray) -> None:
    """cameras.json of the world x_est with x_true = s Q x_est + o: R_est = R Q, t_est = (R o + t) / s."""
    d = json.loads(src.read_text())
    for cam in d["cameras"].values():
        for fr in cam["frames"]:
            R, t = np.array(fr["R"]), np.array(fr["t"])
            fr["R"], fr["t"] = (R @ Q).tolist(), ((R @ o + t) / s).tolist()
    dst.write_text(json.dumps(d))


def _rotation(axis, angle):
    import cv2

    return cv2.Rodrigues(np.asarray(axis, np.float64) / np.linalg.norm(axis) * angle)[0]


def test_camera_similarity_recovers_a_known_one(tiny_take, tmp_path):
    from mocap.cameras import read_cameras_json
    from mocap.evaluate.align import camera_similarity

    Q, s, o = _rotation([0.3, -1.0, 0.4], 0.7), 1.37, np.array([0.5, -2.0, 0.3])
    _similar_cameras(tiny_take / "cameras.json", tmp_path / "est.json", Q, s, o)
    sim = camera_similarity(read_cameras_json(tmp_path / "est.json"), read_cameras_json(tiny_take / "cameras.json"))
    np.testing.assert_allclose(sim.Q, Q, atol=1e-6)
    assert sim.s == pytest.approx(s, rel=1e-6)
    np.testing.assert_allclose(sim.o, o, atol=1e-6)
    assert sim.describe()["rotation_deg"] == pytest.approx(np.degrees(0.7), abs=1e-4)
    same = camera_similarity(read_cameras_json(tiny_take / "cameras.json"), read_cameras_json(tiny_take / "cameras.json"))
    np.testing.assert_allclose(same.Q, np.eye(3), atol=1e-9)
    assert same.s == pytest.approx(1.0) and np.allclose(same.o, 0, atol=1e-9)


def test_evaluate_aligned_by_the_cameras_scores_like_the_true_world(tiny_take, tmp_path):
    """A result expressed in another world (rotated, scaled, moved) scores as in the true world
    once carried back by the cameras' similarity; unaligned it is far off."""
    import shutil

    out, take = _make_pair(tmp_path)
    shutil.copy(tiny_take / "cameras.json", take / "cameras.json")
    plain = evaluate(out, take, plot=False)
    Q, s, o = _rotation([1.0, 0.2, 0.0], 0.4), 0.8, np.array([1.0, 0.5, -0.2])
    _similar_cameras(take / "cameras.json", tmp_path / "est.json", Q, s, o)
    data = dict(np.load(out / "motion.npz", allow_pickle=False))
    for k in ("vertices", "keypoints_coco17", "joints"):
        data[k] = (((data[k].astype(np.float64) - o) @ Q) / s).astype(np.float32)  # x_est = Q^T (x - o) / s
    moved = tmp_path / "moved"
    save_npz_atomic(moved / "motion.npz", data)
    far = evaluate(moved, take, plot=False)
    aligned = evaluate(moved, take, plot=False, align_cameras=tmp_path / "est.json")
    assert far["marker_error_cm"]["mean"] > 20
    assert aligned["marker_error_cm"]["mean"] == pytest.approx(plain["marker_error_cm"]["mean"], abs=0.1)
    assert aligned["mpjpe_cm"]["mean"] == pytest.approx(plain["mpjpe_cm"]["mean"], abs=0.1)
    assert aligned["alignment"]["scale"] == pytest.approx(s, rel=1e-6)
