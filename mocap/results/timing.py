"""``OUT/timing.json``: seconds per frame, in total and per stage, and the device used.

Stages accumulate wall-clock seconds over the run (:class:`StageTimer`); the file divides them by
the number of tracked frames, as the paper reports its running time (seconds per frame).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from contextlib import contextmanager
from pathlib import Path

from mocap.errors import InputError


class StageTimer:
    """Accumulates wall-clock seconds per named stage.

    Example::

        timer = StageTimer()
        with timer("render"):
            ...
        write_timing(out / "timing.json", T, timer.seconds, "cpu")
    """

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self._start = time.perf_counter()

    @contextmanager
    def __call__(self, stage: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - t0

    def add(self, stage: str, seconds: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + float(seconds)

    def elapsed(self) -> float:
        """Wall-clock seconds since the timer was made (the run's total)."""
        return time.perf_counter() - self._start


def timing_dict(frames: int, seconds_per_stage: Mapping[str, float], device: str) -> dict:
    """The timing.json content.

    Args:
        frames: number of tracked frames T (> 0).
        seconds_per_stage: total seconds spent in each stage over the run; a ``"total"`` entry
            is the run's wall-clock time (default: the sum of the stages).
        device: what ran it, e.g. ``"cpu"`` or ``"cuda:0 (NVIDIA H100)"``.
    """
    if int(frames) <= 0:
        raise InputError(f"timing needs a positive frame count, got {frames}")
    secs = {str(k): float(v) for k, v in seconds_per_stage.items()}
    bad = [k for k, v in secs.items() if not v >= 0]
    if bad:
        raise InputError(f"timing: stage '{bad[0]}' has an invalid duration {secs[bad[0]]}")
    total = secs.pop("total", sum(secs.values()))
    per_frame = {"total": total / frames}
    per_frame.update({k: v / frames for k, v in secs.items()})
    return {"frames": int(frames), "seconds_per_frame": per_frame, "device": str(device)}


def write_json_atomic(path: str | os.PathLike, data) -> Path:
    """JSON into a temporary file renamed into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def write_timing(path: str | os.PathLike, frames: int, seconds_per_stage: Mapping[str, float], device: str) -> Path:
    """Write timing.json (see :func:`timing_dict`)."""
    return write_json_atomic(path, timing_dict(frames, seconds_per_stage, device))
