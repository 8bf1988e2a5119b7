"""The two optimizers of the paper: interacting simulated annealing (global, hierarchical) and
the gradient refinement of eq. (8) against image edges (shooting method or torch optimizers)."""

from mocap.optimize.contour import (
    ContourPoints,
    as_contour_points,
    contour_from_vertices,
    contour_points,
    contour_points_3d,
)
from mocap.optimize.edges import EdgeMap, edge_map, find_edge_correspondences, image_to_float
from mocap.optimize.isa import (
    HierarchicalResult,
    ISAConfig,
    ISAResult,
    hierarchical_isa,
    initial_spreads,
    isa_optimize,
)
from mocap.optimize.mutation import apply_limits, gaussian_step, mutation_covariance
from mocap.optimize.refine import (
    Correspondences,
    RefineConfig,
    RefineResult,
    data_energy,
    data_linearization,
    find_correspondences,
    refine_objective,
    refine_pose,
)
from mocap.optimize.regularizer import ar_prediction, regularizer_energy
from mocap.optimize.resample import multinomial_indices, resample_indices, select, systematic_indices
from mocap.optimize.schedule import adaptive_beta, effective_fraction, normalized_weights, polynomial_beta
from mocap.optimize.shooting import lasso_objective, shooting, soft_threshold

__all__ = [
    "ContourPoints", "as_contour_points", "contour_from_vertices", "contour_points", "contour_points_3d",
    "EdgeMap", "edge_map", "find_edge_correspondences", "image_to_float",
    "HierarchicalResult", "ISAConfig", "ISAResult", "hierarchical_isa", "initial_spreads", "isa_optimize",
    "apply_limits", "gaussian_step", "mutation_covariance",
    "Correspondences", "RefineConfig", "RefineResult", "data_energy", "data_linearization", "find_correspondences",
    "refine_objective", "refine_pose",
    "ar_prediction", "regularizer_energy",
    "multinomial_indices", "resample_indices", "select", "systematic_indices",
    "adaptive_beta", "effective_fraction", "normalized_weights", "polynomial_beta",
    "lasso_objective", "shooting", "soft_threshold",
]  # fmt: skip
