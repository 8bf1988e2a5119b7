"""The Fig. 15 baselines: graph-cut segmentation, PoseCut's energy, both trackers on the tiny take."""

import itertools
import json

import numpy as np
import pytest
import torch

from mocap.baselines import METHODS, HaslerConfig, PoseCutConfig
from mocap.baselines.graphcut import contrast_pairwise, graph_cut, labelling_energy
from mocap.config import from_dict, load_config
from mocap.errors import ConfigError
from mocap.track.run import TrackRequest

# small sampler budgets: the tests check the machinery and a loose accuracy bound, not the numbers
FAST = {
    "posecut": ["triangles=2000", "sampler.iterations=2", "sampler.extra_particles=4", "checkpoint_every=1"],
    "hasler": ["iterations=2", "sampler.iterations=2", "sampler.extra_particles=6", "later_iterations=1",
               "refine.outer_iterations=1", "checkpoint_every=1"],
}
# worst frame measured on the tiny take (frames 0-2, FAST settings): PoseCut 5.6 cm, Hasler 4.5 cm;
# the bounds keep a margin of about 1.6x (PoseCut drifts: its min-cut energy ranks a pose a few cm
# off below the true one from frame 3 on)
BOUND_CM = {"posecut": 9.0, "hasler": 7.5}


def _disc_image(seed=0, H=48, W=64, noise=0.25):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:H, :W]
    disc = (yy - 22) ** 2 + (xx - 30) ** 2 < 14**2
    fg, bg = np.array([0.8, 0.3, 0.2]), np.array([0.2, 0.4, 0.7])
    img = np.where(disc[..., None], fg, bg) + rng.normal(0, noise, (H, W, 3))
    return img, disc, fg, bg


def _gauss_unaries(img, fg, bg, noise):
    """-log N(I; colour, noise^2 I) of each label, shifted to be >= 0."""
    ufg = ((img - fg) ** 2).sum(-1) / (2 * noise**2)
    ubg = ((img - bg) ** 2).sum(-1) / (2 * noise**2)
    m = np.minimum(ufg, ubg)
    return ufg - m, ubg - m


def test_graph_cut_recovers_a_noisy_disc():
    img, disc, fg, bg = _disc_image()
    ufg, ubg = _gauss_unaries(img, fg, bg, 0.25)
    iou = lambda a, b: (a & b).sum() / (a | b).sum()  # noqa: E731
    noisy = ufg < ubg  # unaries alone
    mask, energy = graph_cut(ufg, ubg, contrast_pairwise(img, lam=2.0, kappa=0.5, connectivity=8))
    assert iou(mask, disc) > 0.95, iou(mask, disc)
    assert iou(mask, disc) > iou(noisy, disc)
    pw = contrast_pairwise(img, lam=2.0, kappa=0.5, connectivity=8)
    assert energy == pytest.approx(labelling_energy(mask, ufg, ubg, pw), rel=1e-9, abs=1e-6)
    assert energy <= labelling_energy(disc, ufg, ubg, pw) + 1e-9  # the cut is a minimum


@pytest.mark.parametrize("connectivity", [4, 8])
def test_graph_cut_is_the_exact_minimum(connectivity):
    """On a 3 x 4 grid every one of the 4096 labellings is tried: the cut's energy is their minimum."""
    rng = np.random.default_rng(connectivity)
    img = rng.random((3, 4, 3))
    ufg, ubg = rng.random((3, 4)) * 2, rng.random((3, 4)) * 2
    pw = contrast_pairwise(img, lam=1.0, kappa=0.3, connectivity=connectivity)
    mask, energy = graph_cut(ufg, ubg, pw)
    best = min(
        labelling_energy(np.array(bits, bool).reshape(3, 4), ufg, ubg, pw)
        for bits in itertools.product([0, 1], repeat=12)
    )
    assert energy == pytest.approx(best, abs=1e-9)
    assert labelling_energy(mask, ufg, ubg, pw) == pytest.approx(best, abs=1e-9)


def test_posecut_energy_is_lowest_near_the_true_pose(tiny_take):
    from mocap.baselines.posecut import PoseCutEnergy, _PoseCutTracker
    from mocap.body import BodyModel
    from mocap.take import Take
    from mocap.track.run import key_frame_poses

    take = Take.open(tiny_take, init="gt")
    model = BodyModel.create(take.init["shape"]["phenotype"])
    cfg = PoseCutConfig()
    key = key_frame_poses(take, model, [0], "gt")[0]
    tr = _PoseCutTracker(take, model, key, torch.Generator().manual_seed(0), cfg)
    gt = np.load(tiny_take / "gt" / "motion.npz")
    t = 3
    true = torch.as_tensor(gt["pose"][list(gt["frame_index"]).index(t)])
    energy = PoseCutEnergy(model, tr.gmms, take, t, true, cfg)
    g = torch.Generator().manual_seed(0)
    pert = true + torch.randn(8, 39, generator=g) * 0.12
    pert[:, :3] = true[:3] + torch.randn(8, 3, generator=g) * 0.04
    e = energy(torch.cat([true[None], model.clamp(pert)]))
    assert e.shape == (9,)
    assert float(e[0]) < float(e[1:].min()), e
    assert energy.cuts == 9 * len(take.names)
    take.close()


def _track(method, take, out, frames=(0, 3), resume=False, extra=()):
    cls, fn = METHODS[method]
    cfg = load_config(cls, None, FAST[method] + list(extra))
    return fn(TrackRequest(take=take, out=out, init="gt", frames=frames, resume=resume, overlays=False,
                           progress=False), cfg)


@pytest.fixture(scope="module")
def tracked(tiny_take, tmp_path_factory):
    """method -> (result folder, summary) of a straight run over frames 0-2 (run once, on demand)."""
    runs = {}

    def get(method):
        if method not in runs:
            out = tmp_path_factory.mktemp("baseline") / method
            runs[method] = (out, _track(method, tiny_take, out))
        return runs[method]

    return get


@pytest.mark.parametrize("method", ["posecut", "hasler"])
def test_baseline_tracks_the_tiny_take(method, tracked, tiny_take):
    from mocap.evaluate import evaluate

    out, summary = tracked(method)
    assert summary["frames"] == 3 and summary["seconds_per_frame"] > 0
    m = np.load(out / "motion.npz")
    for key in ("pose", "dof_names", "frame_index", "joints", "joint_names", "keypoints_coco17", "vertices",
                "faces", "shape", "uncertainty"):
        assert key in m.files, key
    assert m["pose"].shape == (3, 39) and list(m["frame_index"]) == [0, 1, 2]
    timing = json.loads((out / "timing.json").read_text())
    assert timing["frames"] == 2 and timing["seconds_per_frame"]["total"] > 0
    assert (out / "motion.bvh").is_file() and (out / "config.yaml").is_file()
    info = json.loads((out / "frames.json").read_text())
    assert info["method"] == method and info["info"][1]["graph_cuts"] > 0
    metrics = evaluate(out, tiny_take, plot=False)
    per_frame = metrics["marker_error_cm"]["per_frame"]
    print(method, "marker error per frame (cm):", per_frame)
    assert per_frame[0] < 1.5
    assert max(per_frame) < BOUND_CM[method], per_frame


def test_posecut_resume_after_kill_equals_straight_run(tracked, tiny_take, tmp_path, monkeypatch):
    from mocap.baselines import posecut

    straight, _ = tracked("posecut")
    real = posecut._PoseCutTracker.__call__
    calls = {"n": 0}

    def dying(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(self, *a, **k)

    killed = tmp_path / "killed"
    monkeypatch.setattr(posecut._PoseCutTracker, "__call__", dying)
    with pytest.raises(KeyboardInterrupt):
        _track("posecut", tiny_take, killed)
    monkeypatch.setattr(posecut._PoseCutTracker, "__call__", real)
    _track("posecut", tiny_take, killed, resume=True)
    np.testing.assert_allclose(np.load(straight / "motion.npz")["pose"], np.load(killed / "motion.npz")["pose"],
                               atol=1e-6)


@pytest.mark.parametrize("cls,data,word", [
    (PoseCutConfig, {"shape_wieght": 1.0}, "shape_wieght"),
    (PoseCutConfig, {"segmentation": {"connectivity": 6}}, "connectivity"),
    (PoseCutConfig, {"sampler": {"iterations": 50}}, "max_cuts_per_frame"),
    (HaslerConfig, {"iterations": 0}, "iterations"),
    (HaslerConfig, {"iterations": "five"}, "iterations"),
    (HaslerConfig, {"spread_decay": 1.5}, "spread_decay"),
    (HaslerConfig, {"device": "cuda"}, "device"),
])
def test_config_errors_are_one_line(cls, data, word, tiny_take, tmp_path):
    with pytest.raises(ConfigError) as e:
        cfg = from_dict(cls, data)
        METHODS["posecut" if cls is PoseCutConfig else "hasler"][1](
            TrackRequest(take=tiny_take, out=tmp_path / "x", init="gt", frames=(0, 2), overlays=False,
                         progress=False), cfg)
    msg = str(e.value)
    assert "\n" not in msg and word in msg, msg


def test_methods_take_dotted_overrides():
    cls, fn = METHODS["hasler"]
    assert load_config(cls, None, ["iterations=1"]).iterations == 1
    assert callable(fn) and METHODS["posecut"][0] is PoseCutConfig
