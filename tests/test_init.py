"""mocap init: MediaPipe keypoint wrapper, IK on exact keypoints, triangulation + IK on a tiny
synthetic take, shape from limb lengths, and the command line's errors and outputs."""

import json

import numpy as np
import pytest
import torch

from mocap.cli import main


@pytest.fixture(scope="module")
def detections(tiny_take):
    """MediaPipe on both views of the tiny take's frame 0 (with masks)."""
    from mocap.init.keypoints import KeypointDetector
    from mocap.take import Take

    take = Take.open(tiny_take, init="none")
    images = take.frames(0)
    with KeypointDetector(segmentation=True) as det:
        d = det(images)
    return take, images, d


def test_keypoint_wrapper_shapes_and_confidences(detections):
    import mediapipe  # noqa: F401  (CI installs it: the test command's --no-deps install)

    take, images, d = detections
    C, H, W = images.shape[:3]
    assert d.uv.shape == (C, 17, 2) and d.conf.shape == (C, 17) and d.mask.shape == (C, H, W)
    assert d.uv.dtype == np.float32 and ((d.conf >= 0) & (d.conf <= 1)).all()
    # the actor is found in both views: confident hips and shoulders inside the image
    torso = [5, 6, 11, 12]
    assert (d.conf[:, torso] > 0.5).all()
    assert ((d.uv[..., 0] >= 0) & (d.uv[..., 0] < W) & (d.uv[..., 1] >= 0) & (d.uv[..., 1] < H))[:, torso].all()
    assert 0.005 < d.mask.mean() < 0.5


def test_blazepose_mapping_is_coco_order():
    from mocap.body import COCO17_NAMES
    from mocap.init.keypoints import BLAZEPOSE_TO_COCO17
    from mediapipe.python.solutions.pose import PoseLandmark

    for name, idx in zip(COCO17_NAMES, BLAZEPOSE_TO_COCO17):
        assert PoseLandmark(idx).name.lower() == name


def test_missing_mediapipe_is_one_line(monkeypatch):
    import builtins

    from mocap.errors import InputError
    from mocap.init import keypoints

    real = builtins.__import__

    def fake(name, *a, **k):
        if name.startswith("mediapipe"):
            raise ModuleNotFoundError("No module named 'mediapipe'", name="mediapipe")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(InputError, match="pip install") as e:
        keypoints.KeypointDetector()
    assert "\n" not in str(e.value)


def test_ik_recovers_a_known_pose_from_exact_keypoints(body):
    """Exact COCO-17 keypoints of the model (plain reference: the model's own forward)."""
    from mocap.init.config import IKConfig
    from mocap.init.ik import fit_pose, initial_global, model_keypoints

    g = torch.Generator().manual_seed(0)
    true = body.clamp(0.35 * torch.randn(2, 39, generator=g))
    true[:, :3] = torch.tensor([[0.3, -0.2, 0.05], [-0.5, 1.0, 0.0]])
    true[:, 3:6] = torch.tensor([[0.0, 0.0, 2.5], [0.1, -0.1, -1.0]])
    X = model_keypoints(body, true)
    w = torch.ones(2, 17)
    # the hips/shoulders start already puts the rest body's hips near the true ones
    start = body.rest_pose(2)
    start[:, :6] = initial_global(body, X, w)
    hips = (model_keypoints(body, start) - X)[:, [11, 12]].norm(dim=-1)
    assert hips.max() < 0.08, hips
    pose, _ = fit_pose(body, X, w, None, IKConfig(global_steps=60, steps=250, prior_sigma=3.0))
    err = (model_keypoints(body, pose) - X).norm(dim=-1)
    assert err.mean() < 0.01 and err.max() < 0.03  # metres
    assert (pose >= body.skeleton.lower).all() and (pose <= body.skeleton.upper).all()
    assert (pose[:, :3] - true[:, :3]).norm(dim=-1).max() < 0.02


def test_triangulation_recovers_exact_keypoints(tiny_take):
    from mocap.init.ik import Views, triangulate_keypoints
    from mocap.take import Take

    take = Take.open(tiny_take, init="none")
    gt = np.load(tiny_take / "gt" / "motion.npz")
    X = torch.as_tensor(gt["keypoints_coco17"][:2], dtype=torch.float64)
    Ks, Rs, ts = zip(*(take.cameras.stack(take.camera_frames(t), dtype=torch.float64) for t in (0, 1)))
    views = Views(Ks[0], torch.stack(Rs), torch.stack(ts), torch.zeros(2, 2, 17, 2, dtype=torch.float64), torch.ones(2, 2, 17, dtype=torch.float64))
    uv, _ = views.project(X)
    views.uv = uv
    Xt, w = triangulate_keypoints(views)
    assert (w > 0).all() and (Xt - X).norm(dim=-1).max() < 1e-6


def test_shape_from_exact_limb_lengths():
    from mocap.init.config import ShapeConfig
    from mocap.init.ik import torch_threads
    from mocap.init.shape import fit_phenotype, rest_keypoints, stature

    true = {"height": 0.3, "proportions": 0.45}
    X = rest_keypoints(true)[None]
    with torch_threads(1):
        ph, report = fit_phenotype(X, torch.ones(1, 17), ShapeConfig(iterations=1, search_steps=7, prior_weight=0.0))
    assert abs(stature(ph) - stature(true)) < 0.02 and report["relative_rms"] < 0.02


def test_init_on_a_tiny_take_within_bound(tiny_take, tmp_path):
    """Keypoints -> triangulation -> shape -> IK at frame 0 of the tiny take, vs its ground truth.

    Measured (320x180, 2 cameras 15 deg apart): MPJPE 5.2 cm, height error 2.4 cm; bounds 15 / 8 cm.
    """
    import shutil

    from mocap.config import from_dict
    from mocap.init.config import InitConfig
    from mocap.init.pipeline import initialize
    from mocap.init.shape import stature
    from mocap.take import Take

    take_dir = tmp_path / "take"
    shutil.copytree(tiny_take, take_dir)
    cfg = from_dict(InitConfig, {"shape": {"frames": 6, "search_steps": 6, "fit_weight": False},
                                 "ik": {"global_steps": 60, "steps": 200}, "silhouette": {"steps": 1}})
    take = Take.open(take_dir, init="none")
    res = initialize(take, [0], cfg, progress=False)
    gt = np.load(take_dir / "gt" / "motion.npz")
    gt_shape = json.loads((take_dir / "gt" / "init.json").read_text())["shape"]["phenotype"]
    kp = res.model(res.poses).keypoints[0]
    mpjpe = float((kp - torch.as_tensor(gt["keypoints_coco17"][0]).float()).norm(dim=-1).mean()) * 100
    height = abs(stature(res.document["shape"]["phenotype"]) - stature(gt_shape)) * 100
    print(f"tiny take: MPJPE {mpjpe:.1f} cm, height error {height:.1f} cm")
    assert mpjpe < 15.0, mpjpe
    assert height < 8.0, height
    doc = res.document
    assert doc["keyframes"][0]["frame"] == 0 and len(doc["keyframes"][0]["pose"]) == 39
    assert set(doc["shape"]["phenotype"]) == {"gender", "age", "muscle", "weight", "height", "proportions"}
    # the silhouette step ran and the document reads back as a take's init.json
    assert "silhouette_error" in res.report
    (take_dir / "init.json").write_text(json.dumps(doc))
    assert Take.open(take_dir).init["keyframes"][0]["frame"] == 0


def test_cli_keeps_existing_init_and_previews(tiny_take, tmp_path, capsys):
    import shutil

    take_dir = tmp_path / "take"
    shutil.copytree(tiny_take, take_dir)
    shutil.copy(take_dir / "gt" / "init.json", take_dir / "init.json")
    before = (take_dir / "init.json").read_text()
    assert main(["init", str(take_dir), "--preview", "--quiet"]) == 0
    assert (take_dir / "init.json").read_text() == before
    assert "kept" in capsys.readouterr().out
    pngs = sorted((take_dir / "init_preview").glob("*.png"))
    assert [p.name for p in pngs] == ["cam1_000000.png", "cam2_000000.png"]


def test_cli_errors(tiny_take, tmp_path, capsys):
    import shutil

    # no take folder
    assert main(["init", str(tmp_path / "nope")]) == 2
    assert "not found" in capsys.readouterr().err
    # no videos
    (tmp_path / "empty").mkdir()
    assert main(["init", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no videos" in err
    # no cameras.json
    take_dir = tmp_path / "take"
    shutil.copytree(tiny_take / "videos", take_dir / "videos")
    assert main(["init", str(take_dir)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cameras.json" in err
    # bad frames / bad setting
    shutil.copy(tiny_take / "cameras.json", take_dir / "cameras.json")
    shutil.copy(tiny_take / "sync.json", take_dir / "sync.json")
    assert main(["init", str(take_dir), "--frames", "0,x"]) == 2
    assert main(["init", str(take_dir), "--frames", "999"]) == 2
    assert main(["init", str(take_dir), "--set", "ik.nope=1"]) == 2
    errs = capsys.readouterr().err.strip().splitlines()
    assert len(errs) == 3 and "--frames" in errs[0] and "outside" in errs[1] and "nope" in errs[2]


def test_one_view_start_when_views_disagree(tiny_take):
    """The fallback for a key frame no two views agree on: a start from one view alone.

    Measured on the tiny take's frame 0 with the true shape: pelvis 13 cm, MPJPE 15 cm (depth
    from the torso's pixel length); bounds 30 cm.
    """
    from mocap.body import BodyModel
    from mocap.init.config import InitConfig
    from mocap.init.ik import model_keypoints, torch_threads
    from mocap.init.pipeline import _monocular_start, _views_as, observe
    from mocap.take import Take

    take = Take.open(tiny_take, init="gt")
    gt = np.load(tiny_take / "gt" / "motion.npz")
    cfg = InitConfig()
    obs = observe(take, [0], cfg, progress=False, segment=False)
    model = BodyModel.create(take.init["shape"]["phenotype"])
    with torch_threads(1):
        pose = _monocular_start(model, _views_as(obs.views, model.dtype), cfg, 0)
    pelvis = float((model(pose).joints[0, 0] - torch.as_tensor(gt["joints"][0, 0])).norm()) * 100
    mpjpe = float((model_keypoints(model, pose)[0] - torch.as_tensor(gt["keypoints_coco17"][0])).norm(dim=-1).mean()) * 100
    assert pelvis < 30.0 and mpjpe < 30.0, (pelvis, mpjpe)
