"""``mocap run`` from raw videos: a tiny synthetic take's videos with its calibration give its sync
offsets, a tracked and scored result; a second run redoes nothing; --redo, --width, missing
stage verbs and bad input."""

import json
from pathlib import Path

import numpy as np
import pytest

from mocap.cli import _load, main

#: a cheap tracker: gradient refinement only, one round (the orchestration is under test here)
CHEAP = ["--set", "sampler.enabled=false", "--set", "refine.outer_iterations=1", "--set", "refine.sweeps=10",
         "--no-overlays"]


@pytest.fixture(scope="module")
def take(tmp_path_factory) -> Path:
    from mocap.synth.take import SynthConfig, synthesize

    out = tmp_path_factory.mktemp("runtake") / "take"
    synthesize(SynthConfig(motion="builtin", cameras=2, frames=3, seed=7, width=320, height=180, max_offset=5,
                           name="run"), out, progress=False)
    return out


def videos(take: Path) -> list[str]:
    return [str(p) for p in sorted((take / "videos").glob("*.mp4"))]


#: a cheap automatic initialization: no silhouette refinement, fewer IK iterations
CHEAP_INIT = ["--init-set", "silhouette.enabled=false", "--init-set", "shape.fit_weight=false",
              "--init-set", "shape.frames=2", "--init-set", "ik.lm_iterations=10"]
#: `mocap init` has landed: the run initializes by itself (no --init gt, no init file)
AUTO_INIT = _load("init") is not None


def given(take: Path) -> list[str]:
    init = CHEAP_INIT if AUTO_INIT else ["--init-file", str(take / "gt" / "init.json")]
    return ["--calibration", str(take / "cameras.json"), *init]


@pytest.fixture(scope="module")
def result(take, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"
    code = main(["run", *videos(take), "--out", str(out), *given(take), "--frames", "0:2", *CHEAP])
    assert code == 0
    return out


def test_end_to_end_from_videos(take, result):
    truth = json.loads((take / "sync.json").read_text())["offsets"]
    assert len(set(truth.values())) == 2
    sync = json.loads((result / "take" / "sync.json").read_text())
    assert sync["offsets"] == truth and sync["method"] == "flash"
    for v in (result / "take" / "videos").iterdir():
        assert v.is_symlink() and v.resolve() == (take / "videos" / v.name).resolve()
    from mocap.cameras import read_cameras_json

    src, got = read_cameras_json(take / "cameras.json"), read_cameras_json(result / "take" / "cameras.json")
    for n in src.names:
        assert np.allclose(got[n].K, src[n].K) and np.allclose(got[n].t, src[n].t)
    m = np.load(result / "result" / "motion.npz")
    assert list(m["frame_index"]) == [0, 1] and m["pose"].shape == (2, 39)
    init = json.loads((result / "take" / "init.json").read_text())
    assert init["keyframes"][0]["frame"] == 0
    if AUTO_INIT:  # found by mocap init, not copied from the truth
        assert init != json.loads((take / "gt" / "init.json").read_text())
    metrics = json.loads((result / "result" / "metrics.json").read_text())
    # the cheap automatic init on a 320x180 take is rough (18 cm measured, seed 7); wrong cameras or a
    # wrong timeline put the actor metres off
    assert metrics["frames"] == 2 and metrics["marker_error_cm"]["max"] < 30.0


def test_init_file_and_offsets_by_hand(take, tmp_path, capsys):
    out = tmp_path / "o"
    truth = take / "gt" / "init.json"
    offsets = json.loads((take / "sync.json").read_text())["offsets"]
    given_offsets = ",".join(f"{n}={o}" for n, o in offsets.items())
    assert main(["run", *videos(take), "--out", str(out), "--calibration", str(take / "cameras.json"),
                 "--init-file", str(truth), "--offsets", given_offsets, "--stop-after", "init"]) == 0
    assert json.loads((out / "take" / "sync.json").read_text())["method"] == "manual"
    assert json.loads((out / "take" / "init.json").read_text()) == json.loads(truth.read_text())
    assert "stopped after init" in capsys.readouterr().out and not (out / "result").exists()


def test_rerun_keeps_every_stage_and_redo(take, result, capsys):
    motion = result / "result" / "motion.npz"
    metrics = result / "result" / "metrics.json"
    t_motion, t_metrics = motion.stat().st_mtime_ns, metrics.stat().st_mtime_ns
    capsys.readouterr()
    assert main(["run", *videos(take), "--out", str(result), *given(take), "--frames", "0:2", *CHEAP]) == 0
    out = capsys.readouterr().out
    assert out.count(": kept") == 6, out
    assert motion.stat().st_mtime_ns == t_motion and metrics.stat().st_mtime_ns == t_metrics
    assert main(["run", *videos(take), "--out", str(result), *given(take), "--redo", "eval"]) == 0
    assert motion.stat().st_mtime_ns == t_motion and metrics.stat().st_mtime_ns != t_metrics
    # the same OUT with other videos is refused rather than mixed
    capsys.readouterr()
    assert main(["run", videos(take)[0], "--out", str(result), *given(take)]) == 2
    err = capsys.readouterr().err.strip()
    assert "made from other videos" in err and "\n" not in err
    # --redo sync redoes what uses the offsets (init, track, eval), not the calibration
    cams = result / "take" / "cameras.json"
    t_cams, t_sync = cams.stat().st_mtime_ns, (result / "take" / "sync.json").stat().st_mtime_ns
    assert main(["run", *videos(take), "--out", str(result), *given(take), "--redo", "sync", "--stop-after", "sync"]) == 0
    assert cams.stat().st_mtime_ns == t_cams and (result / "take" / "sync.json").stat().st_mtime_ns != t_sync
    assert not (result / "take" / "init.json").exists() and not (result / "result").exists()


def test_downscaled_footage(take, tmp_path):
    out = tmp_path / "half"
    code = main(["run", *videos(take), "--out", str(out), *given(take), "--width", "160", "--stop-after", "calibrate"])
    assert code == 0
    footage = json.loads((out / "take" / "footage.json").read_text())
    assert all(v["width"] == 160 and v["height"] == 90 and "re-encoded" in v["how"] for v in footage["videos"].values())
    truth = json.loads((take / "sync.json").read_text())["offsets"]
    assert json.loads((out / "take" / "sync.json").read_text())["offsets"] == truth  # no frame lost or added
    from mocap.cameras import read_cameras_json
    from mocap.take import Take

    src, got = read_cameras_json(take / "cameras.json"), read_cameras_json(out / "take" / "cameras.json")
    for n in src.names:
        assert (got[n].width, got[n].height) == (160, 90)
        assert float(got[n].K[0, 0]) == pytest.approx(float(src[n].K[0, 0]) / 2)
    t = Take.open(out / "take", init="none")
    assert t.frames(0).shape == (2, 90, 160, 3) and t.offsets == truth
    assert not (out / "take" / "init.json").exists() and not (out / "result").exists()


def test_missing_stage_verbs_stop_with_one_line(take, tmp_path, capsys):
    if _load("calibrate") is None:
        assert main(["run", *videos(take), "--out", str(tmp_path / "a"), "--stop-after", "calibrate"]) == 3
        err = capsys.readouterr().err.strip().splitlines()
        assert "stage 'calibrate'" in err[-1] and "--calibration FILE" in err[-1]
    if _load("init") is None:
        assert main(["run", *videos(take), "--out", str(tmp_path / "b"), "--calibration", str(take / "cameras.json"),
                     "--stop-after", "init"]) == 3
        err = capsys.readouterr().err.strip().splitlines()
        assert "stage 'init'" in err[-1] and "--init-file FILE" in err[-1]
        assert (tmp_path / "b" / "take" / "cameras.json").is_file()  # the stages before it are kept


def test_bad_input(take, tmp_path, capsys):
    def fails(argv, msg):
        assert main(["run", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert msg in err and "\n" not in err, err

    fails([str(tmp_path / "nope.mp4"), "--out", str(tmp_path / "o")], "video not found")
    other = tmp_path / "other"
    other.mkdir()
    (other / "cam1.mp4").symlink_to(videos(take)[0])
    fails([videos(take)[0], str(other / "cam1.mp4"), "--out", str(tmp_path / "o")], "two videos are named 'cam1'")
    (other / "x.mp4").symlink_to(videos(take)[0])
    fails([str(other / "x.mp4"), "--out", str(tmp_path / "o2"), "--calibration", str(take / "cameras.json")],
          "no camera 'x'")
    fails([*videos(take), "--out", str(tmp_path / "o3"), "--calibration", str(tmp_path / "none.json")],
          "--calibration")


def _qca(path: Path, name: str, K: np.ndarray, window: tuple[int, int, int, int]) -> Path:
    """A Qualisys .qca.txt with one still camera at the origin looking along +z (OpenCV axes)."""
    left, top, right, bottom = window
    N = np.diag([1.0, -1.0, -1.0])  # Qualisys camera axes of R = I
    r = " ".join(f'r{i + 1}{j + 1}="{float(N[i, j])!r}"' for i in range(3) for j in range(3))
    path.write_text(
        f'<?xml version="1.0"?><calibration><cameras><camera active="1" serial="{name}">'
        f'<fov_video left="{left}" top="{top}" right="{right}" bottom="{bottom}"/>'
        f'<transform x="0" y="0" z="0" {r}/>'
        f'<intrinsic focalLengthU="{float(K[0, 0] * 64)!r}" focalLengthV="{float(K[1, 1] * 64)!r}" centerPointU="{float(K[0, 2] * 64)!r}" '
        f'centerPointV="{float(K[1, 2] * 64)!r}" radialDistortion1="0" radialDistortion2="0" radialDistortion3="0" '
        f'tangentalDistortion1="0" tangentalDistortion2="0"/></camera></cameras></calibration>')
    return path


def test_calibration_fitted_to_the_footage(tmp_path):
    from mocap.cameras import Camera, CameraSet, write_cameras_json
    from mocap.commands.run import fit_calibration
    from mocap.errors import CalibrationError

    K = np.array([[600.0, 0, 319.5], [0, 600.0, 179.5], [0, 0, 1]])
    qca = _qca(tmp_path / "rig.qca.txt", "a", K, (0, 0, 639, 359))  # calibrated at 640x360
    # source video 320x180, downscaled to 160x90 by --width: K follows both scalings
    footage = {"a": {"width": 160, "height": 90, "source_size": [320, 180], "fps": 50.0, "source_fps": 50.0,
                     "frames": 10, "rotation": 0}}
    cam = fit_calibration(qca, footage)["a"]
    assert (cam.width, cam.height, cam.fps) == (160, 90, 50.0)
    assert float(cam.K[0, 0]) == pytest.approx(150.0) and float(cam.K[0, 2]) == pytest.approx(79.5)
    # a calibration of another frame shape, or one without the video's camera, is refused
    tall = CameraSet([Camera("a", 90, 160, 50.0, np.diag([100.0, 100, 1]), None, np.eye(3), np.zeros(3))])
    write_cameras_json(tmp_path / "tall.json", tall)
    with pytest.raises(CalibrationError, match="not one frame at another scale"):
        fit_calibration(tmp_path / "tall.json", footage)
    with pytest.raises(CalibrationError, match="no camera 'b'"):
        fit_calibration(qca, {"b": footage["a"]})
