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
    synthesize(SynthConfig(motion="builtin", cameras=2, frames=3, seed=4, width=320, height=180, max_offset=5,
                           name="run"), out, progress=False)
    return out


def videos(take: Path) -> list[str]:
    return [str(p) for p in sorted((take / "videos").glob("*.mp4"))]


def given(take: Path) -> list[str]:
    return ["--calibration", str(take / "cameras.json"), "--init-file", str(take / "gt" / "init.json")]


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
    metrics = json.loads((result / "result" / "metrics.json").read_text())
    assert metrics["frames"] == 2 and metrics["marker_error_cm"]["max"] < 10.0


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
