"""The tracker end to end on a tiny synthetic take: accuracy bound, result files, resume."""

import json

import numpy as np
import pytest

from mocap.config import load_config
from mocap.track.config import TrackConfig
from mocap.track.run import TrackRequest, track

FAST = ["sampler.isa.iterations=6", "window.stride=2", "checkpoint_every=1"]


def run_track(take, out, frames=(0, None), overrides=(), resume=False, cameras=None):
    cfg = load_config(TrackConfig, None, FAST + list(overrides))
    return track(TrackRequest(take=take, out=out, init="gt", frames=frames, resume=resume, cameras=cameras,
                              overlays=False, progress=False), cfg)


@pytest.fixture(scope="module")
def tracked(tiny_take, tmp_path_factory):
    out = tmp_path_factory.mktemp("res") / "a"
    summary = run_track(tiny_take, out, frames=(0, 4))
    return out, summary


def test_result_files_follow_the_contract(tracked):
    out, summary = tracked
    assert summary["frames"] == 4
    m = np.load(out / "motion.npz")
    assert m["pose"].shape == (4, 39) and list(m["frame_index"]) == [0, 1, 2, 3]
    assert m["keypoints_coco17"].shape == (4, 17, 3) and m["uncertainty"].shape == (4, 39)
    timing = json.loads((out / "timing.json").read_text())
    assert timing["frames"] == 3 and timing["seconds_per_frame"]["total"] > 0
    assert {"sampling", "refinement", "raster"} <= set(timing["seconds_per_frame"])
    assert (out / "config.yaml").is_file() and (out / "motion.bvh").is_file()


def test_tracks_within_a_bound(tracked, tiny_take):
    from mocap.evaluate import evaluate

    out, _ = tracked
    metrics = evaluate(out, tiny_take, plot=False)
    per_frame = metrics["marker_error_cm"]["per_frame"]
    assert per_frame[0] < 1.5  # the registered frame-0 pose (the fit of the true mesh)
    assert max(per_frame) < 8.0, per_frame


def test_resume_after_kill_equals_straight_run(tiny_take, tmp_path, tracked, monkeypatch):
    from mocap.track.tracker import Tracker

    straight, _ = tracked
    out = tmp_path / "killed"
    real = Tracker.track_frame
    calls = {"n": 0}

    def dying(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(self, *a, **k)

    monkeypatch.setattr(Tracker, "track_frame", dying)
    with pytest.raises(KeyboardInterrupt):
        run_track(tiny_take, out, frames=(0, 4))
    monkeypatch.setattr(Tracker, "track_frame", real)
    run_track(tiny_take, out, frames=(0, 4), resume=True)
    a = np.load(straight / "motion.npz")["pose"]
    b = np.load(out / "motion.npz")["pose"]
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_one_camera_works(tiny_take, tmp_path):
    summary = run_track(tiny_take, tmp_path / "mono", frames=(0, 2), overrides=["sampler.isa.iterations=3"],
                        cameras=["cam1"])
    assert summary["frames"] == 2
    assert np.load(tmp_path / "mono" / "motion.npz")["pose"].shape == (2, 39)


def test_cli_errors(tiny_take, tmp_path, capsys):
    from mocap.cli import main

    assert main(["track", str(tiny_take), "--out", str(tmp_path / "x"), "--set", "sampler.isa.iteratons=3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "iteratons" in err[0]
    assert main(["track", str(tmp_path / "missing"), "--out", str(tmp_path / "y")]) == 2
    assert main(["track", str(tiny_take), "--out", str(tmp_path / "z"), "--frames", "5:2", "--init", "gt"]) == 2


def _level(history, reference, n=3):
    from types import SimpleNamespace

    from mocap.track.config import LossConfig
    from mocap.track.tracker import Tracker

    me = SimpleNamespace(cfg=SimpleNamespace(loss=LossConfig(reference=reference, history=n)),
                         _energy_history=list(history))
    return Tracker.energy_level(me)


def test_loss_level_anchored_keeps_the_start_running_follows_drift():
    """A slow drift raises E_opt frame by frame (walk: 0.28 -> 0.38 while the error grew 1 -> 18 cm):
    the running median follows it, the anchored level stays at the first frames' energy."""
    drift = [float("nan")] + [0.28 + 0.005 * k for k in range(25)]
    assert _level(drift[:3], "anchored") is None  # fewer than 3 finite energies
    anchored, running = _level(drift, "anchored"), _level(drift, "running")
    assert anchored == pytest.approx(0.285)
    assert running == pytest.approx(0.28 + 0.005 * 23)
    e = 0.28 + 0.005 * 25
    assert e > 1.2 * anchored and not e > 1.2 * running


def test_frames_json_has_confidence(tracked):
    out, _ = tracked
    f = json.loads((out / "frames.json").read_text())
    assert f["frame_index"] == [0, 1, 2, 3] and len(f["confidence"]) == 4
    assert all(0 < c <= 1 for c in f["confidence"])
    assert f["contact_feet"] == [0, 0, 0, 0]  # the foot-contact term is off by default


def test_contact_term_pins_a_foot(tiny_take, tmp_path):
    """contact.weight > 0: the tiny take's actor stands on both feet, so from frame 2 on (two
    finished frames) the term pins at least one of them."""
    run_track(tiny_take, tmp_path / "c", frames=(0, 4), overrides=["contact.weight=0.01"])
    feet = json.loads((tmp_path / "c" / "frames.json").read_text())["contact_feet"]
    assert feet[:2] == [0, 0] and max(feet) >= 1, feet


def test_contact_config_checked():
    from mocap.errors import ConfigError

    with pytest.raises(ConfigError, match="contact"):
        load_config(TrackConfig, None, ["contact.scale=0"])


def test_loss_config_checked():
    from mocap.errors import ConfigError

    with pytest.raises(ConfigError, match="energy_ratio"):
        load_config(TrackConfig, None, ["loss.energy_ratio=0.9"])
    with pytest.raises(ConfigError, match="reference"):
        load_config(TrackConfig, None, ["loss.reference=sometimes"])


def test_soft_model_view_term_in_refinement(tiny_take, tmp_path, monkeypatch):
    """refine_soft_model_view > 0 adds the differentiable eq. (6) term to the refinement: it is
    evaluated with gradients, and the frame still tracks within the bound."""
    import mocap.track.tracker as tr
    from mocap.evaluate import evaluate

    calls = []
    real = tr.soft_model_view_from_verts

    def spy(verts, *a, **k):
        e = real(verts, *a, **k)
        calls.append(bool(e.requires_grad))
        return e

    monkeypatch.setattr(tr, "soft_model_view_from_verts", spy)
    out = tmp_path / "soft"
    # gradient-only model of the term, one round: the autograd Hessian costs 39 backward passes
    run_track(tiny_take, out, frames=(0, 2),
              overrides=["refine_soft_model_view=0.5", "refine.extra_hessian=false", "refine.outer_iterations=2"])
    assert any(calls)  # evaluated with gradients (and without, in the step control)
    assert evaluate(out, tiny_take, plot=False)["marker_error_cm"]["max"] < 8.0


def test_cli_scale_reads_downscaled(tiny_take, tmp_path, monkeypatch):
    """--scale 0.5 opens the take at half size (intrinsics halved) and tracks it; a bad scale
    is one line."""
    from mocap.cli import main
    from mocap.take import Take

    sizes = []
    real_open = Take.open

    def spy(*a, **k):
        t = real_open(*a, **k)
        sizes.append((t.cameras[0].width, t.cameras[0].height, float(t.cameras[0].K[0][0])))
        return t

    monkeypatch.setattr(Take, "open", staticmethod(spy))
    full = real_open(tiny_take, init="gt")
    out = tmp_path / "half"
    assert main(["track", str(tiny_take), "--out", str(out), "--init", "gt", "--frames", "0:2", "--scale", "0.5",
                 "--no-overlays", "--set", "sampler.isa.iterations=3", "--set", "window.stride=1"]) == 0
    w, h, fx = sizes[0]
    assert (w, h) == (full.cameras[0].width // 2, full.cameras[0].height // 2)
    assert fx == pytest.approx(float(full.cameras[0].K[0][0]) / 2, rel=0.02)
    assert np.load(out / "motion.npz")["pose"].shape == (2, 39)
    assert main(["track", str(tiny_take), "--out", str(tmp_path / "bad"), "--init", "gt", "--scale", "2"]) == 2


def test_refine_keep_ratio_decides_whether_the_refined_pose_is_kept(tiny_take, tmp_path, tracked):
    """null keeps the refinement on every tracked frame (the paper); a ratio no refined pose can
    meet keeps none; frames.json says which frames kept it (the key frame never does)."""
    from mocap.errors import ConfigError

    out, _ = tracked
    default = json.loads((out / "frames.json").read_text())["refined"]
    assert len(default) == 4 and default[0] is False and all(isinstance(r, bool) for r in default)
    fast = ["sampler.isa.iterations=3"]
    run_track(tiny_take, tmp_path / "always", frames=(0, 3), overrides=fast + ["refine_keep_ratio=null"])
    run_track(tiny_take, tmp_path / "never", frames=(0, 3), overrides=fast + ["refine_keep_ratio=1e-9"])
    always = json.loads((tmp_path / "always" / "frames.json").read_text())["refined"]
    never = json.loads((tmp_path / "never" / "frames.json").read_text())["refined"]
    assert always == [False, True, True] and never == [False, False, False]
    a = np.load(tmp_path / "always" / "motion.npz")["pose"]
    b = np.load(tmp_path / "never" / "motion.npz")["pose"]
    assert np.abs(a[1:] - b[1:]).max() > 1e-4  # the kept refinement moved the pose
    with pytest.raises(ConfigError, match="refine_keep_ratio"):
        load_config(TrackConfig, None, ["refine_keep_ratio=0"])
