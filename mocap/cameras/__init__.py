"""Cameras: pinhole + OpenCV distortion projection, rays, calibration model, file I/O, importers.

Conventions (the project contract): ``x_cam = R x_world + t``; OpenCV camera axes; pixel
coordinates as OpenCV (integer = pixel centre); world z up, metres. Tensor functions are batched
over leading dimensions that broadcast (points (B, 1, V, 3) against cameras (1, C, ...)).
"""

from .camera import Camera, CameraSet, StackedCameras
from .import_colmap import colmap_intrinsics, find_colmap_model, import_colmap
from .import_qualisys import import_qualisys, probe_video
from .importers import calibration_kind, import_calibration
from .io_json import cameras_from_dict, cameras_to_dict, read_cameras_json, write_cameras_json
from .pinhole import (
    apply_intrinsics,
    camera_centers,
    distort_normalized,
    pixels_to_normalized,
    project,
    undistort_normalized,
    undistort_points,
    world_to_camera,
)
from .rays import pixel_rays, plucker, point_line_distance_plucker
from .triangulate import triangulate_dlt
from .undistort import undistort_image, undistortion_maps

__all__ = [
    "Camera",
    "CameraSet",
    "StackedCameras",
    "apply_intrinsics",
    "calibration_kind",
    "camera_centers",
    "cameras_from_dict",
    "cameras_to_dict",
    "colmap_intrinsics",
    "distort_normalized",
    "find_colmap_model",
    "import_calibration",
    "import_colmap",
    "import_qualisys",
    "pixel_rays",
    "pixels_to_normalized",
    "plucker",
    "point_line_distance_plucker",
    "probe_video",
    "project",
    "read_cameras_json",
    "triangulate_dlt",
    "undistort_image",
    "undistort_normalized",
    "undistort_points",
    "undistortion_maps",
    "world_to_camera",
    "write_cameras_json",
]
