"""Body keypoints in the tracker: the term beside E_opt, and re-initialization of lost frames
(MediaPipe -> triangulation -> IK)."""

import json

import numpy as np
import pytest
import torch

from mocap.config import load_config
from mocap.track.config import TrackConfig

FAST = ["sampler.isa.iterations=4", "window.stride=2", "checkpoint_every=1"]


@pytest.fixture(scope="module")
def true_body(tiny_take):
    from mocap.body import BodyModel

    shape = json.loads((tiny_take / "gt" / "init.json").read_text())["shape"]["phenotype"]
    return BodyModel.create(shape)


def test_keypoint_proposal_moves_a_wrong_pose_toward_the_truth(tiny_take, true_body):
    """Knees, hips and shoulders turned 0.7 rad off the true pose: the keypoint fit started there
    lands closer to the truth (tiny take, 320x180: measured 10.1 -> 5.9 cm MPJPE in December 2026's
    first environment, 10.1 -> 7.4 cm with the packages of constraints.txt)."""
    from mocap.take import Take
    from mocap.track.keypoints import FrameKeypoints, KeypointProposer

    take = Take.open(tiny_take, init="gt")
    gt = np.load(tiny_take / "gt" / "motion.npz")
    t = 3
    truth = torch.as_tensor(gt["pose"][list(gt["frame_index"]).index(t)], dtype=true_body.dtype)
    names = true_body.skeleton.dof_names
    wrong = truth.clone()
    for i, n in enumerate(names):
        if n.endswith(("hip_flex", "knee_flex", "shoulder_flex")):
            wrong[i] += 0.7
    wrong = true_body.clamp(wrong[None])[0]
    frame_kp = FrameKeypoints(take)
    prop = KeypointProposer(frame_kp, true_body)
    try:
        pose = prop.propose(t, wrong)
    finally:
        frame_kp.close()
    assert pose is not None and pose.shape == (39,), prop.last_report
    kp = true_body(torch.stack([truth, wrong, pose])).keypoints
    before = float((kp[1] - kp[0]).norm(dim=-1).mean()) * 100
    after = float((kp[2] - kp[0]).norm(dim=-1).mean()) * 100
    print(f"keypoint re-init: MPJPE {before:.1f} -> {after:.1f} cm, {prop.last_report}")
    assert before > 5.0, "the perturbation must move the limbs"
    assert after < 0.8 * before and after < 10.0, (before, after)
    assert (pose >= true_body.skeleton.lower - 1e-6).all() and (pose <= true_body.skeleton.upper + 1e-6).all()


def test_lost_frames_are_reinitialized_and_reported(tiny_take, tmp_path, monkeypatch):
    """Every tracked frame judged lost (a tiny reference level): each gets the wide and the keypoint
    candidate, frames.json says which one was kept, timing has the re-initialization's share."""
    from mocap.track.run import TrackRequest, track
    from mocap.track.tracker import Tracker

    monkeypatch.setattr(Tracker, "energy_level", lambda self: 1e-6)
    seen = []
    real = Tracker._sample

    def counting(self, energy_of, start, scale):
        seen.append(scale)
        return real(self, energy_of, start, scale)

    monkeypatch.setattr(Tracker, "_sample", counting)
    cfg = load_config(TrackConfig, None, FAST + ["loss.keypoints=always", "loss.wide_with_keypoints=true"])
    out = tmp_path / "lost"
    track(TrackRequest(take=tiny_take, out=out, init="gt", frames=(0, 3), overlays=False, progress=False), cfg)
    f = json.loads((out / "frames.json").read_text())
    assert f["lost"] == [1, 2] and f["recovered"] == []
    assert set(f["reinit"]) == {"1", "2"} and set(f["reinit"].values()) <= {"tracked", "wide", "keypoints"}
    # per lost frame: the normal sampling, the one around the keypoint proposal and the wide one
    assert seen == [1.0, 1.0, cfg.loss.reinit_spread] * 2
    assert "reinit" in json.loads((out / "timing.json").read_text())["seconds_per_frame"]


def test_reinit_candidates_that_jump_are_not_kept(tiny_take, tmp_path, monkeypatch):
    """loss.max_jump: a candidate whose keypoints leave the prediction by more is never kept
    (here: any move at all), so every lost frame keeps the tracked pose."""
    from mocap.track.run import TrackRequest, track
    from mocap.track.tracker import Tracker

    monkeypatch.setattr(Tracker, "energy_level", lambda self: 1e-6)
    cfg = load_config(TrackConfig, None, FAST + ["loss.keypoints=always", "loss.wide_with_keypoints=true",
                                                 "loss.max_jump=0.000000001"])
    out = tmp_path / "jump"
    track(TrackRequest(take=tiny_take, out=out, init="gt", frames=(0, 3), overlays=False, progress=False), cfg)
    f = json.loads((out / "frames.json").read_text())
    assert f["reinit"] == {"1": "tracked", "2": "tracked"}


def test_keypoints_on_without_mediapipe_is_one_line(tiny_take, tmp_path, monkeypatch):
    import mocap.track.keypoints as reinit
    from mocap.errors import InputError
    from mocap.track.run import TrackRequest, track

    monkeypatch.setattr(reinit, "keypoints_available", lambda: False)
    cfg = load_config(TrackConfig, None, FAST + ["loss.keypoints=always", "keypoints.weight=0"])
    with pytest.raises(InputError, match="loss.keypoints=always needs MediaPipe"):
        track(TrackRequest(take=tiny_take, out=tmp_path / "x", init="gt", frames=(0, 2), overlays=False, progress=False), cfg)
    # 'auto' without MediaPipe tracks on with the wide sampling only
    cfg = load_config(TrackConfig, None, FAST + ["loss.keypoints=auto", "keypoints.weight=0"])
    track(TrackRequest(take=tiny_take, out=tmp_path / "y", init="gt", frames=(0, 2), overlays=False, progress=False), cfg)


def test_keypoint_term_in_tracking(tiny_take, tmp_path):
    """keypoints.weight > 0: detections every frame, in sampling and refinement; tracks within the
    bound of the plain tracker (test_track.test_tracks_within_a_bound)."""
    from mocap.evaluate import evaluate
    from mocap.track.run import TrackRequest, track

    cfg = load_config(TrackConfig, None, FAST + ["keypoints.weight=0.05", "loss.keypoints=never"])
    out = tmp_path / "kp"
    track(TrackRequest(take=tiny_take, out=out, init="gt", frames=(0, 4), overlays=False, progress=False), cfg)
    timing = json.loads((out / "timing.json").read_text())["seconds_per_frame"]
    assert timing["keypoints"] > 0
    per_frame = evaluate(out, tiny_take, plot=False)["marker_error_cm"]["per_frame"]
    assert max(per_frame) < 8.0, per_frame
    # the key frame's keypoint offsets were fitted and reported (cm, one row per COCO keypoint)
    offsets = np.array(json.loads((out / "frames.json").read_text())["keypoint_offsets_cm"])
    assert offsets.shape == (17, 3) and np.isfinite(offsets).all() and np.abs(offsets).max() < 30


def test_keypoint_offsets_off(tiny_take, tmp_path):
    from mocap.track.run import TrackRequest, track

    cfg = load_config(TrackConfig, None, FAST + ["keypoints.weight=0.05", "keypoints.offsets=false", "loss.keypoints=never"])
    out = tmp_path / "kp"
    track(TrackRequest(take=tiny_take, out=out, init="gt", frames=(0, 2), overlays=False, progress=False), cfg)
    assert json.loads((out / "frames.json").read_text())["keypoint_offsets_cm"] is None


@pytest.mark.parametrize("signal", ["appearance", "total"])
def test_loss_signal(tiny_take, tmp_path, monkeypatch, signal):
    """Frames are judged by E_opt alone unless loss.signal=total: a keypoint term of 100 shows in
    the judged energies only then."""
    import mocap.track.tracker as tracker
    from mocap.track.run import TrackRequest, track

    monkeypatch.setattr(tracker, "keypoint_term", lambda kp3d, obs: 100.0 + 0.0 * kp3d.sum((1, 2)))
    cfg = load_config(TrackConfig, None, FAST + ["keypoints.weight=1", "loss.keypoints=never", f"loss.signal={signal}"])
    out = tmp_path / signal
    track(TrackRequest(take=tiny_take, out=out, init="gt", frames=(0, 3), overlays=False, progress=False), cfg)
    judged = np.array(torch.load(out / "checkpoint.pt", weights_only=True)["state"]["energies"])
    total = np.array(json.loads((out / "frames.json").read_text())["energy"][1:])
    assert len(judged) == 2 and (total > 100).all()
    assert ((judged > 100) if signal == "total" else (judged < 10)).all(), judged


def test_keypoint_term_without_mediapipe_is_one_line(tiny_take, tmp_path, monkeypatch):
    import mocap.track.keypoints as kp
    from mocap.errors import InputError
    from mocap.track.run import TrackRequest, track

    monkeypatch.setattr(kp, "keypoints_available", lambda: False)
    cfg = load_config(TrackConfig, None, FAST + ["keypoints.weight=0.05"])
    with pytest.raises(InputError, match="keypoints.weight > 0 needs MediaPipe"):
        track(TrackRequest(take=tiny_take, out=tmp_path / "x", init="gt", frames=(0, 2), overlays=False, progress=False), cfg)


def test_keypoints_mode_checked():
    from mocap.errors import ConfigError

    with pytest.raises(ConfigError, match="keypoints"):
        load_config(TrackConfig, None, ["loss.keypoints=maybe"])
    with pytest.raises(ConfigError, match="loss.signal"):
        load_config(TrackConfig, None, ["loss.signal=energy"])
    with pytest.raises(ConfigError, match="offset_prior"):
        load_config(TrackConfig, None, ["keypoints.offset_prior=0"])
    with pytest.raises(ConfigError, match="keypoints.weight"):
        load_config(TrackConfig, None, ["keypoints.weight=-1"])
