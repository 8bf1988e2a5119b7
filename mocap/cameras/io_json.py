"""Read and write ``cameras.json``, the project's calibration file (see the contract).

::

    {"units": "m", "up": [0, 0, 1],
     "cameras": {NAME: {"width": W, "height": H, "fps": F, "K": 3x3, "dist": [k1, k2, p1, p2, k3],
                        "R": 3x3, "t": 3}}}          # still camera
                       {..., "frames": [{"R": 3x3, "t": 3}, ...]}   # moving: one per video frame

``x_cam = R x_world + t``, OpenCV camera axes, world z up, metres. On reading, "units" may also be
"cm" or "mm" (translations are converted to metres); a missing "units" means metres and a missing
"up" means z up. Unknown extra keys are ignored. Every problem raises a one-line CalibrationError
naming the file, the camera and the field.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CalibrationError
from .camera import Camera, CameraSet
from .validate import as_array

__all__ = ["read_cameras_json", "write_cameras_json", "cameras_from_dict", "cameras_to_dict"]

_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
_REQUIRED = ("width", "height", "fps", "K", "dist")


def read_cameras_json(path: str | os.PathLike) -> CameraSet:
    """Read and validate a ``cameras.json`` file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CalibrationError(f"{path}: calibration file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CalibrationError(f"{path}: cannot read the calibration file ({e.__class__.__name__})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise CalibrationError(f"{path}: not valid JSON ({e.msg}, line {e.lineno} column {e.colno})") from None
    return cameras_from_dict(data, source=str(path))


def cameras_from_dict(data: Any, source: str = "cameras.json") -> CameraSet:
    """Validate the parsed JSON of a ``cameras.json`` and build the rig."""
    if not isinstance(data, dict):
        raise CalibrationError(f"{source}: the top level must be a JSON object")
    units = data.get("units", "m")
    if units not in _UNITS:
        raise CalibrationError(f"{source}: field 'units' must be one of {', '.join(_UNITS)}, got {units!r}")
    scale = _UNITS[units]
    cams = data.get("cameras")
    if cams is None:
        raise CalibrationError(f"{source}: missing field 'cameras'")
    if not isinstance(cams, dict) or not cams:
        raise CalibrationError(f"{source}: field 'cameras' must be a non-empty object of NAME: camera")
    cameras = []
    for name, entry in cams.items():
        try:
            cameras.append(_camera_from_entry(name, entry, scale))
        except CalibrationError as e:
            raise CalibrationError(f"{source}: {e}") from None
    try:
        return CameraSet(cameras, up=data.get("up", (0.0, 0.0, 1.0)))
    except CalibrationError as e:
        raise CalibrationError(f"{source}: {e}") from None


def _camera_from_entry(name: str, entry: Any, scale: float) -> Camera:
    where = f"camera '{name}'"
    if not isinstance(entry, dict):
        raise CalibrationError(f"{where}: must be a JSON object")
    for key in _REQUIRED:
        if key not in entry:
            raise CalibrationError(f"{where}: missing field '{key}'")
    has_still = "R" in entry or "t" in entry
    if has_still and "frames" in entry:
        raise CalibrationError(f"{where}: give either 'R' and 't' (still) or 'frames' (moving), not both")
    if "frames" in entry:
        frames = entry["frames"]
        if not isinstance(frames, list) or not frames:
            raise CalibrationError(f"{where}: field 'frames' must be a non-empty list of {{'R', 't'}}")
        Rs, ts = [], []
        for i, fr in enumerate(frames):
            if not isinstance(fr, dict):
                raise CalibrationError(f"{where}: field 'frames[{i}]' must be an object with 'R' and 't'")
            for key in ("R", "t"):
                if key not in fr:
                    raise CalibrationError(f"{where}: missing field 'frames[{i}].{key}'")
            Rs.append(as_array(fr["R"], (3, 3), where, f"frames[{i}].R"))
            ts.append(as_array(fr["t"], (3,), where, f"frames[{i}].t"))
        R, t = np.stack(Rs), np.stack(ts)
    else:
        for key in ("R", "t"):
            if key not in entry:
                raise CalibrationError(f"{where}: missing field '{key}' (or 'frames' for a moving camera)")
        R = as_array(entry["R"], (3, 3), where, "R")
        t = as_array(entry["t"], (3,), where, "t")
    return Camera(
        name=name,
        width=entry["width"],
        height=entry["height"],
        fps=entry["fps"],
        K=entry["K"],
        dist=entry["dist"],
        R=R,
        t=t * scale,
    )


def cameras_to_dict(cameras: CameraSet) -> dict:
    """The JSON-ready dict of a rig (metres, plain Python floats)."""
    out: dict[str, Any] = {"units": "m", "up": list(cameras.up), "cameras": {}}
    for cam in cameras:
        entry: dict[str, Any] = {
            "width": cam.width,
            "height": cam.height,
            "fps": cam.fps,
            "K": cam.K.tolist(),
            "dist": cam.dist.tolist(),
        }
        if cam.is_moving:
            entry["frames"] = [{"R": R.tolist(), "t": t.tolist()} for R, t in zip(cam.R, cam.t)]
        else:
            entry["R"] = cam.R.tolist()
            entry["t"] = cam.t.tolist()
        out["cameras"][cam.name] = entry
    return out


# innermost lists of numbers on one line: a 3x3 matrix takes 5 lines instead of 15
_NUMBER_LIST = re.compile(r"\[\s*([-+0-9.eE,\s]+?)\s*\]")


def write_cameras_json(path: str | os.PathLike, cameras: CameraSet) -> Path:
    """Write a rig as ``cameras.json`` (atomically: a temporary file renamed into place)."""
    path = Path(path)
    text = json.dumps(cameras_to_dict(cameras), indent=2)
    text = _NUMBER_LIST.sub(lambda m: "[" + " ".join(m.group(1).split()) + "]", text)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path
