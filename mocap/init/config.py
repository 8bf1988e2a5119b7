"""The settings of ``mocap init`` (all chosen: the paper registers its key frames by hand)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from mocap.config import param


@dataclass
class KeypointConfig:
    """2D keypoints from MediaPipe Pose."""

    model_complexity: int = param(1, "BlazePose model: 0 lite, 1 full, 2 heavy")
    min_confidence: float = param(0.3, "keypoints below this visibility are not used")
    min_detection_confidence: float = param(0.3, "MediaPipe person detector threshold")


@dataclass
class IKConfig:
    """Inverse kinematics of the 39-DoF skeleton to the keypoints (Adam by autograd, clamped)."""

    sigma_3d: float = param(0.1, "metres: scale of the triangulated-keypoint residual (weak: two close views give poor depth; 0.03 was 0.6 cm worse on take1)")
    sigma_2d: float = param(4.0, "pixels: scale of the reprojected-keypoint residual")
    weight_2d: float = param(1.0, "weight of the 2D reprojection term next to the 3D one")
    prior_sigma: float = param(0.7, "radians: spread of the pose prior toward rest (unobserved DoFs)")
    solver: Literal["lm", "adam"] = param("lm", "Levenberg-Marquardt (IRLS, batched forward-difference Jacobian) or Adam by autograd")
    lm_iterations: int = param(40, "LM iterations on all 39 DoFs (the global stage takes global_steps / 10)")
    global_steps: int = param(100, "Adam steps on the 6 global DoFs first")
    steps: int = param(300, "Adam steps on all 39 DoFs")
    lr: float = param(0.03, "Adam step size (radians / metres)")
    max_reprojection_px: float = param(25.0, "a triangulated keypoint reprojecting worse than this is dropped")
    search_frames: int = param(6, "a key frame whose torso two views disagree on starts from the nearest good frame this close")
    gate_px: float = param(30.0, "then a view whose median keypoint is farther than this from that start is not used")


@dataclass
class ShapeConfig:
    """anny phenotype from the limb lengths of the triangulated keypoints and the masks."""

    fit: bool = param(True, "fit the phenotype (false: anny's average, every value 0.5)")
    frames: int = param(10, "frames spread over the take whose triangulated limbs give the lengths (with the key frames)")
    names: list[str] = param(["height", "proportions"], "phenotype values fitted to the limb lengths")
    max_relative_rms: float = param(0.2, "limb lengths fitted worse than this (relative RMS) keep the template (take1: 0.09; a failing view: 0.41)")
    prior_weight: float = param(0.02, "pull of every fitted value toward 0.5 (relative length units)")
    iterations: int = param(2, "coordinate-search sweeps over the fitted values")
    search_steps: int = param(8, "golden-section steps per value and sweep")
    fit_weight: bool = param(False, "choose 'weight' (girth) by the silhouette overlap with the MediaPipe masks (off: the scores differed by <1.5 % and picked 0.3 for a true 0.57 and 0.7 for a true 0.21)")
    weight_values: list[float] = param([0.3, 0.5, 0.7], "candidate 'weight' values tried against the masks")


@dataclass
class SilhouetteConfig:
    """A few gradient steps of the pose on soft coverage vs the MediaPipe person mask."""

    enabled: bool = param(True, "refine the key-frame poses on the masks")
    steps: int = param(8, "Adam steps (each renders every key frame and view: ~1 s on a laptop core)")
    lr: float = param(0.005, "Adam step size")
    stride: int = param(4, "pixel stride of the coverage images")
    sigma: float = param(0.5, "soft-coverage edge width, full-resolution pixels (wider inflates the union of ~5000 triangles)")
    weight: float = param(1.0, "weight of the silhouette term next to the keypoint terms")


@dataclass
class InitConfig:
    """``mocap init``: automatic pose at the key frames and the actor shape."""

    keypoints: KeypointConfig = param(KeypointConfig(), "MediaPipe keypoints")
    ik: IKConfig = param(IKConfig(), "inverse kinematics")
    shape: ShapeConfig = param(ShapeConfig(), "actor shape")
    silhouette: SilhouetteConfig = param(SilhouetteConfig(), "silhouette refinement")
    threads: int = param(1, "torch threads during init (0: torch's default); small ops, and on a shared 2-core CPU 2 threads ran 10x slower")
