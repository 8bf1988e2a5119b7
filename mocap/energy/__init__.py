"""The consistency energies of the paper (eqs. 6 and 7, section 4.1), batched over particles x cameras."""

from mocap.energy.covered import Covered, covered_pixels
from mocap.energy.model_view import (
    foreground_distance,
    model_view_covered,
    model_view_energy,
    model_view_fast,
    pixel_ratio,
)
from mocap.energy.objective import (
    EnergyConfig,
    EnergyContext,
    EnergyTerms,
    PoseEnergy,
    energy_opt,
    make_hop_test,
    register_term,
    registered_terms,
)
from mocap.energy.observation import FrameObservation, build_observation
from mocap.energy.soft import soft_model_view_energy, soft_model_view_from_verts
from mocap.energy.view_view import HopTest, view_view_energy
from mocap.energy.window import grid_shape, project_points, rect_mask, sample_window, window_coords

__all__ = [
    "Covered",
    "covered_pixels",
    "model_view_covered",
    "model_view_fast",
    "EnergyConfig",
    "EnergyContext",
    "EnergyTerms",
    "FrameObservation",
    "HopTest",
    "PoseEnergy",
    "build_observation",
    "energy_opt",
    "foreground_distance",
    "grid_shape",
    "make_hop_test",
    "model_view_energy",
    "pixel_ratio",
    "project_points",
    "rect_mask",
    "register_term",
    "registered_terms",
    "sample_window",
    "soft_model_view_energy",
    "soft_model_view_from_verts",
    "view_view_energy",
    "window_coords",
]
