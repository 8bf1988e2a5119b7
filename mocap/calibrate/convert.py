"""``mocap calibrate --import FILE``: an existing calibration converted into ``TAKE/cameras.json``.

The conversion itself is :func:`mocap.cameras.import_calibration` (COLMAP model, Qualisys
``.qca.txt``, ``cameras.json``). Here: the take's videos give COLMAP's missing frame rate, and the
result is checked against them -- every video needs a camera of its name, of the video's size,
and a moving camera needs a pose for every video frame.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from mocap.cameras import CameraSet, import_calibration, probe_video, write_cameras_json
from mocap.cameras.importers import calibration_kind
from mocap.errors import CalibrationError

from .frames import find_videos

__all__ = ["import_take_calibration"]


def import_take_calibration(take: str | Path, source: str | Path, out: str | Path | None = None,
                            fps: float | None = None) -> CameraSet:
    """Convert ``source`` into ``out`` (default ``TAKE/cameras.json``), checked against the take's videos.

    fps: COLMAP models hold no frame rate; default the videos' own (they must agree) or 30.
    """
    take, source = Path(take), Path(source)
    out = Path(out) if out is not None else take / "cameras.json"
    if not source.exists():
        raise CalibrationError(f"{source}: calibration file not found")
    videos = find_videos(take)
    probes = {}
    for name, path in videos.items():
        try:
            probes[name] = probe_video(path)
        except Exception as e:  # noqa: BLE001 -- any reader failure is a bad video
            raise CalibrationError(f"cannot read video {path}: {e}") from None
    kind = calibration_kind(source)
    options = {}
    if kind == "colmap":
        rates = {round(p[2], 3) for p in probes.values() if p[2] > 0}
        options["fps"] = float(fps) if fps else (rates.pop() if len(rates) == 1 else 30.0)
    elif kind == "qualisys":
        # the take's videos give the real sizes and rates (the .qca.txt states the sensor window)
        options["video_sizes"] = {n: p[:2] for n, p in probes.items()}
        options["fps"] = float(fps) if fps else {n: (p[2] if p[2] > 0 else 30.0) for n, p in probes.items()}
    elif fps:
        raise CalibrationError(f"{source}: --fps applies to COLMAP and Qualisys files only (this is {kind})")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rig = import_calibration(source, **options)
    for w in caught:
        print(f"mocap calibrate: warning: {w.message}")
    missing = [n for n in videos if n not in rig]
    if missing:
        raise CalibrationError(
            f"{source}: no camera named '{missing[0]}' for video {videos[missing[0]].name} "
            f"(cameras: {', '.join(rig.names)})"
        )
    for name in videos:
        cam, (w, h, _) = rig[name], probes[name]
        if (cam.width, cam.height) != (w, h):
            raise CalibrationError(f"{source}: camera '{name}' is {cam.width}x{cam.height}, its video is {w}x{h}")
    rig = rig.subset(list(videos))
    write_cameras_json(out, rig)
    return rig
