"""Read any supported calibration by its type: cameras.json, a COLMAP model, a Qualisys .qca.txt."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import CalibrationError
from .camera import CameraSet
from .import_colmap import find_colmap_model, import_colmap
from .import_qualisys import import_qualisys
from .io_json import read_cameras_json

__all__ = ["import_calibration", "calibration_kind"]


def calibration_kind(path: str | os.PathLike) -> str:
    """"json", "colmap" or "qualisys" for a calibration path (CalibrationError when none fits).

    A folder is a COLMAP model (itself, ``sparse/0`` or ``0``) or a take holding ``cameras.json``;
    a file is told by its name (``.json``, ``.qca.txt``/``.qca``) or else by its first bytes.
    """
    path = Path(path)
    if path.is_dir():
        if find_colmap_model(path) is not None:
            return "colmap"
        if (path / "cameras.json").is_file():
            return "json"
        raise CalibrationError(f"{path}: folder holds no COLMAP model and no cameras.json")
    if not path.is_file():
        raise CalibrationError(f"{path}: calibration file not found")
    name = path.name.lower()
    if name.endswith(".json"):
        return "json"
    if name.endswith(".qca.txt") or name.endswith(".qca"):
        return "qualisys"
    if name in ("cameras.bin", "cameras.txt", "images.bin", "images.txt"):
        return "colmap"
    head = path.read_bytes()[:512].lstrip()
    if head.startswith(b"{"):
        return "json"
    if head.startswith(b"<") and b"<calibration" in head:
        return "qualisys"
    raise CalibrationError(f"{path}: unknown calibration format (expected cameras.json, a COLMAP model or .qca.txt)")


def import_calibration(path: str | os.PathLike, **options) -> CameraSet:
    """Read a calibration of any supported kind; ``options`` go to the importer of that kind."""
    path = Path(path)
    kind = calibration_kind(path)
    if kind == "colmap":
        return import_colmap(path.parent if path.is_file() else path, **options)
    if kind == "qualisys":
        return import_qualisys(path, **options)
    if options:
        raise CalibrationError(f"{path}: cameras.json takes no import options ({', '.join(options)})")
    return read_cameras_json(path / "cameras.json" if path.is_dir() else path)
