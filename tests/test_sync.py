"""``mocap sync``: the flash of a synthetic take gives its known offsets exactly; no flash, a step
of brightness, bad --offsets: one line and a non-zero exit; the detector on brightness curves."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mocap.cli import main
from mocap.errors import InputError
from mocap.sync import DEFAULT_LEAD, detect_flash, flash_offsets
from mocap.synth.light import FLASH, FLASH_LEAD
from mocap.synth.video import H264Writer, read_frames

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def synth_take(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sync") / "take"
    cmd = [sys.executable, "-m", "mocap", "synth", "--motion", "builtin", "--cameras", "3", "--frames", "4",
           "--width", "320", "--height", "180", "--seed", "11", "--max-offset", "9", "--light", "changing",
           "--quiet", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


def videos_only(take: Path, dest: Path) -> Path:
    (dest / "videos").mkdir(parents=True)
    for v in (take / "videos").glob("*.mp4"):
        (dest / "videos" / v.name).symlink_to(v)
    return dest


def test_lead_is_the_synthetic_protocols():
    assert DEFAULT_LEAD == FLASH_LEAD


def test_synthetic_take_offsets_recovered_exactly(synth_take, tmp_path, capsys):
    truth = json.loads((synth_take / "sync.json").read_text())["offsets"]
    assert len(set(truth.values())) > 1  # the cameras really start at different times
    take = videos_only(synth_take, tmp_path / "t")
    assert main(["sync", str(take), "--quiet"]) == 0
    got = json.loads((take / "sync.json").read_text())
    assert got["offsets"] == truth
    assert got["method"] == "flash" and got["lead"] == FLASH_LEAD
    assert got["confidence"] > 0.9
    for name, f in got["flash"].items():
        assert f["video_frame"] == truth[name] - FLASH_LEAD
        assert 1 <= f["frames"] <= len(FLASH) and f["snr"] > 50
    assert "confidence" in capsys.readouterr().out


def test_manual_offsets_and_their_errors(synth_take, tmp_path, capsys):
    take = videos_only(synth_take, tmp_path / "t")
    names = sorted(p.stem for p in (take / "videos").glob("*.mp4"))
    given = ",".join(f"{n}={i + 2}" for i, n in enumerate(names))
    assert main(["sync", str(take), "--offsets", given]) == 0
    assert json.loads((take / "sync.json").read_text()) == {
        "offsets": {n: i + 2 for i, n in enumerate(names)}, "method": "manual", "confidence": 1.0}
    capsys.readouterr()
    for bad, msg in [(f"{names[0]}=-1", "must be >= 0"), (f"{names[0]}=x", "must be an integer"),
                     ("nope=1", "no camera 'nope'"), (f"{names[0]}=1", f"no offset for camera '{names[1]}'"),
                     ("cam1", "expected NAME=FRAMES")]:
        assert main(["sync", str(take), "--offsets", bad]) == 2
        err = capsys.readouterr().err.strip()
        assert msg in err and "\n" not in err, err
    assert main(["sync", str(tmp_path / "missing")]) == 2
    assert "take folder not found" in capsys.readouterr().err


def _rewrite(dst: Path, frames: np.ndarray) -> Path:
    w = H264Writer(dst, frames.shape[2], frames.shape[1], 60.0, crf=18, preset="ultrafast")
    for f in frames:
        w.write(f)
    w.close()
    return dst


def test_video_without_flash_is_an_error(synth_take, tmp_path, capsys):
    truth = json.loads((synth_take / "sync.json").read_text())["offsets"]
    name = min(truth, key=truth.get)
    frames = read_frames(synth_take / "videos" / f"{name}.mp4")
    take = tmp_path / "t"
    # the same footage from just after the flash: camera shake, changing light, no flash
    _rewrite(take / "videos" / "a.mp4", frames[truth[name] - FLASH_LEAD + len(FLASH) + 1:])
    assert main(["sync", str(take), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "a.mp4: no flash found" in err and "--offsets" in err and "\n" not in err
    assert not (take / "sync.json").exists()
    # a brightness step that stays up (exposure change) is no flash either
    step = frames[-10:].copy()
    step[5:] = np.clip(step[5:].astype(int) + 60, 0, 255).astype(np.uint8)
    _rewrite(take / "videos" / "a.mp4", step)
    with pytest.raises(InputError, match="no flash found"):
        flash_offsets({"a": take / "videos" / "a.mp4"}, progress=False)


def test_flash_too_late_for_the_lead(synth_take, tmp_path):
    truth = json.loads((synth_take / "sync.json").read_text())["offsets"]
    name = min(truth, key=truth.get)
    frames = read_frames(synth_take / "videos" / f"{name}.mp4")[: truth[name] - 2]  # ends before timeline frame 0
    v = _rewrite(tmp_path / "v.mp4", frames)
    with pytest.raises(InputError, match="past the video's end"):
        flash_offsets({"a": v}, progress=False)
    r = flash_offsets({"a": v}, lead=3, progress=False)
    assert r.offsets == {"a": truth[name] - FLASH_LEAD + 3}


def test_detector_on_curves():
    rng = np.random.default_rng(0)
    base = 120 + np.cumsum(rng.normal(0, 0.3, 200))  # slow drift and noise
    b = base.copy()
    b[90:93] += [80, 50, 20]
    f = detect_flash(b, 30.0)
    assert f.frame == 90 and f.frames == 2 and f.rise == pytest.approx(80, abs=3) and f.confidence > 0.9
    # rolling shutter: the flash starts during frame 89's exposure and lights 60 % of its rows
    b2 = b.copy()
    b2[89] += 48
    assert detect_flash(b2, 30.0).frame == 89
    b2[89] = base[89] + 20  # 25 %: the first frame over half the pulse is 90
    assert detect_flash(b2, 30.0).frame == 90
    # a second, weaker flash lowers the confidence; the stronger one wins
    b3 = b.copy()
    b3[150:152] += [60, 30]
    f3 = detect_flash(b3, 30.0)
    assert f3.frame == 90 and 0.1 < f3.confidence < 0.4
    # a lasting step is not a pulse; a weak bump is below the thresholds
    with pytest.raises(InputError, match="no flash"):
        detect_flash(np.r_[base[:100], base[100:] + 80], 30.0, name="step")
    with pytest.raises(InputError, match="no flash"):
        detect_flash(np.r_[base[:100], base[100:102] + 2, base[102:]], 30.0)


def test_unequal_rates_are_refused_before_looking(synth_take, tmp_path, capsys):
    frames = read_frames(next((synth_take / "videos").glob("*.mp4")))
    take = tmp_path / "t"
    _rewrite(take / "videos" / "a.mp4", frames)
    w = H264Writer(take / "videos" / "b.mp4", frames.shape[2], frames.shape[1], 30.0, crf=18, preset="ultrafast")
    for f in frames:
        w.write(f)
    w.close()
    assert main(["sync", str(take), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "different frame rates (a 60 fps, b 30 fps)" in err and "\n" not in err
