"""Evaluation against ground truth: the paper's marker error, MPJPE, ``mocap eval``."""

from mocap.evaluate.closest import SurfacePoints, closest_on_triangles, closest_points, surface_points
from mocap.evaluate.evaluate import LOST_CM, evaluate, summary
from mocap.evaluate.joints import common_joints, mpjpe
from mocap.evaluate.markers import MarkerTie, marker_distances, marker_error, tie_markers
from mocap.evaluate.plot import plot_marker_error

__all__ = [
    "LOST_CM", "MarkerTie", "SurfacePoints", "closest_on_triangles", "closest_points",
    "common_joints", "evaluate", "marker_distances", "marker_error", "mpjpe",
    "plot_marker_error", "summary", "surface_points", "tie_markers",
]
