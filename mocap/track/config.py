"""The full config of a tracking run: one typed section per stage of the pipeline.

``experiments/configs/paper.yaml`` spells out the paper's settings; every field documents
whether its number is the paper's or chosen here (see :func:`mocap.config.field_docs`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from mocap.appearance import BackgroundModelConfig, ForegroundModelConfig
from mocap.appearance.keyframes import KeyFrameConfig
from mocap.appearance.warp import WarpConfig
from mocap.body.partition import DEFAULT_PARTITION
from mocap.config import param
from mocap.energy import EnergyConfig
from mocap.optimize import ISAConfig, RefineConfig
from mocap.track.window import WindowConfig


@dataclass
class BodyConfig:
    """The character model."""

    triangles: int = param(5000, "triangles of the decimated anny mesh (~5000 in the paper)", "paper")


@dataclass
class SamplerConfig:
    """Hierarchical interacting simulated annealing (paper section 4.2)."""

    enabled: bool = param(True, "run ISA (off: gradient refinement only, the paper's Fig. 12 baseline)", "paper")
    isa: ISAConfig = param(
        ISAConfig(estimate="best", spread_joint=0.06, spread_translation=0.02, spread_global_rotation=0.03),
        "annealing, resampling and mutation settings (spreads sized to 60 fps inter-frame motion)",
    )
    partition: dict[str, list[str]] = param(
        DEFAULT_PARTITION, "stages in order: name -> DoF names or prefixes (global+torso first)", "paper"
    )
    render_static_once: bool = param(
        True, "limb stages: rasterize the unmoved body once, only the limb per particle (exact)", "chosen"
    )
    prior_weight: float = param(
        0.02, "weight of a Gaussian pull toward the predicted pose in the sampled energy, in units of "
        "the initial spreads (0 = the paper: no prior in E_opt)", "chosen"
    )


@dataclass
class KeypointTermConfig:
    """2D body keypoints (MediaPipe BlazePose) as a term beside E_opt (ours, not the paper's)."""

    weight: float = param(
        0.15, "weight of the keypoint reprojection term (mocap.energy.keypoints) added to E_opt in sampling "
        "and refinement; needs the keypoints extra (0 = off, the paper's purely generative energy). Walk, "
        "dev tier, frames 0:40: 0 -> 8.37 cm mean marker error, 16 frames lost; 0.05 -> 4.55 cm, 3 lost; "
        "0.15 -> 4.10 cm, 0 lost", "chosen"
    )
    sigma: float = param(0.02, "residual scale as a fraction of the image height (5.4 px at 270 rows)", "chosen")
    offsets: bool = param(
        True, "fit one rest-space offset per model keypoint at the key frames (known poses) so the term "
        "pulls toward where the detector puts this actor's joints, not anny's regressor's "
        "(mocap.energy.keypoint_offsets)", "chosen"
    )
    offset_prior: float = param(0.05, "metres: ridge scale of those offsets (unseen components stay 0)", "chosen")
    min_confidence: float = param(0.3, "detections below this visibility are not used", "chosen")
    model_complexity: int = param(1, "BlazePose model: 0 lite, 1 full, 2 heavy", "chosen")

    def validate(self) -> None:
        from mocap.errors import ConfigError

        if not self.offset_prior > 0:
            raise ConfigError(f"keypoints.offset_prior must be > 0, got {self.offset_prior}")
        if self.weight < 0 or not self.sigma > 0:
            raise ConfigError(f"keypoints.weight must be >= 0 and keypoints.sigma > 0, got {self.weight}, {self.sigma}")
        if self.model_complexity not in (0, 1, 2):
            raise ConfigError(f"keypoints.model_complexity must be 0, 1 or 2, got {self.model_complexity}")


@dataclass
class ContactConfig:
    """Planted feet do not slide (mocap.energy.contact; ours, not the paper's)."""

    weight: float = param(
        0.0, "weight of the foot-contact term in sampling and refinement (0 = off, the paper). Pins a foot "
        "on the ground where it was put down. Off by default: on the 5-degree karate take (dev tier) the "
        "body slid up to 15 cm along the viewing direction with both feet on the floor, but weight 0.01 "
        "left the error where it was (frames 45-64: 5-15 cm either way)", "chosen"
    )
    height_margin: float = param(0.03, "metres above the key frame's standing ankle height still on the ground", "chosen")
    max_speed: float = param(0.02, "metres per frame a foot in contact may move (above: it is stepping)", "chosen")
    scale: float = param(0.01, "metres of horizontal slide at which the term's cost turns from quadratic to linear", "chosen")

    def validate(self) -> None:
        from mocap.errors import ConfigError

        if self.weight < 0 or not self.scale > 0 or self.height_margin < 0 or not self.max_speed > 0:
            raise ConfigError("contact.weight and contact.height_margin must be >= 0, contact.scale and contact.max_speed > 0")


@dataclass
class LossConfig:
    """Detection of tracking loss and re-initialization."""

    enabled: bool = param(True, "judge each frame and re-initialize lost ones", "chosen")
    reference: Literal["anchored", "running"] = param(
        "anchored",
        "energy level a frame is judged against: 'anchored' = the median of the first `history` tracked "
        "frames, kept (slow drift raises E_opt with the error: a running median follows it and never "
        "fires); 'running' = the median of the last `history` frames",
        "chosen",
    )
    signal: Literal["appearance", "total"] = param(
        "appearance",
        "what a frame is judged by: 'appearance' = E_opt alone (model-view, view-view), 'total' = the sampled "
        "energy with the keypoint term and the prior. Walk, dev tier, 100 frames: 'total' judged most frames "
        "after frame 20 lost, as detection noise raised the keypoint term, at a 4-6 cm joint error throughout",
        "chosen",
    )
    energy_ratio: float = param(1.2, "lost when the signal exceeds the reference level by this factor", "chosen")
    history: int = param(10, "frames in the reference median", "chosen")
    max_jump: float = param(
        0.15, "metres: a re-initialization candidate whose COCO keypoints lie farther than this from the "
        "predicted pose's, on average, is not kept (a body does not jump between frames; walk, dev tier, "
        "frame 61: a fit to a bad detection, turned about the pelvis, was 27 cm away and scored lower "
        "than the truth; kept recoveries were 4-6 cm away)", "chosen"
    )
    reinit_spread: float = param(2.5, "spread multiplier of the re-initialization's wider sampling", "chosen")
    keypoints: Literal["auto", "always", "never"] = param(
        "auto",
        "re-initialization also samples around the pose fitted to body keypoints (MediaPipe in every view, "
        "triangulation, IK); kept only where E_opt is lower. 'auto' = when the keypoints extra is installed, "
        "'always' = an error without it, 'never' = wide sampling only",
        "chosen",
    )
    wide_with_keypoints: bool = param(
        False, "also run the wide sampling when a keypoint proposal exists (walk, dev tier: it was kept in "
        "none of 44 lost frames, and costs one more ISA run per lost frame)", "chosen"
    )

    def validate(self) -> None:
        from mocap.errors import ConfigError

        if not self.energy_ratio > 1.0:
            raise ConfigError(f"loss.energy_ratio must be > 1, got {self.energy_ratio}")
        if not self.max_jump > 0:
            raise ConfigError(f"loss.max_jump must be > 0, got {self.max_jump}")
        if self.history < 1:
            raise ConfigError(f"loss.history must be >= 1, got {self.history}")
        if self.reference not in ("anchored", "running"):
            raise ConfigError(f"loss.reference must be 'anchored' or 'running', got '{self.reference}'")
        if self.signal not in ("appearance", "total"):
            raise ConfigError(f"loss.signal must be 'appearance' or 'total', got '{self.signal}'")
        if self.keypoints not in ("auto", "always", "never"):
            raise ConfigError(f"loss.keypoints must be 'auto', 'always' or 'never', got '{self.keypoints}'")


#: The paper's own choices where our defaults differ (``experiments/configs/paper.yaml``).
#: Our defaults differ in three measured ways: eq. (3)'s squared Mahalanobis distance capped at
#: tau = 1 saturates on real textures (a pixel of its own cluster scores ~2.4 at the median), so
#: we scale it by 1/9 (cap near 3 sigma); the ISA estimate is the best particle rather than the
#: weighted mean; a weak Gaussian prior toward the prediction keeps DoFs the images barely
#: constrain from random-walking; and the view-view term is off, because on our steady-light
#: synthetic takes it ranked wrong poses below the true one (it rewards poses whose pixels are
#: mutually visible in both cameras) and doubled the joint error over 4 frames; and the refined
#: pose is kept only where it does not raise E_opt by more than 2 %. Past the paper, a
#: 2D keypoint term (MediaPipe) sits beside E_opt and proposes poses for lost frames: E_opt alone
#: let a hidden arm drift (see KeypointTermConfig.weight).
PAPER_OVERRIDES: tuple[str, ...] = (
    "keypoints.weight=0.0",
    "loss.keypoints=never",
    "background.distance_scale=1.0",
    "foreground.distance_scale=1.0",
    "sampler.isa.estimate=weighted_mean",
    "sampler.prior_weight=0.0",
    "energy.use_view_view=true",
    "refine_keep_ratio=null",
)


@dataclass
class TrackConfig:
    """Everything a tracking run uses; saved resolved as OUT/config.yaml."""

    seed: int = param(0, "seed of every random choice (same seed, same result)", "chosen")
    device: Literal["auto", "cpu", "cuda"] = param("auto", "where the tensors live", "chosen")
    body: BodyConfig = param(BodyConfig(), "character model")
    keyframes: KeyFrameConfig = param(
        KeyFrameConfig(count=1, frames=[0]), "key frames of the appearance models (first frame by default)"
    )
    background: BackgroundModelConfig = param(
        BackgroundModelConfig(distance_scale=9.0), "background grid models (eq. 3 capped near 3 sigma)"
    )
    use_background: bool = param(True, "with a background model (off: psi_b = tau, Fig. 11 baseline)", "paper")
    warp: WarpConfig = param(WarpConfig(), "as-similar-as-possible background warping")
    foreground: ForegroundModelConfig = param(
        ForegroundModelConfig(distance_scale=9.0), "per-triangle foreground models (eq. 3 capped near 3 sigma)"
    )
    energy: EnergyConfig = param(
        EnergyConfig(use_view_view=False), "E_opt terms and weights (view-view off: see PAPER_OVERRIDES)"
    )
    window: WindowConfig = param(WindowConfig(), "bounding rectangles and pixel stride")
    sampler: SamplerConfig = param(SamplerConfig(), "hierarchical ISA")
    refine: RefineConfig = param(
        RefineConfig(ar_coeffs=(1.6, -0.6, 0.0)),
        "gradient refinement, eqs. (8)-(10); AR(3) damped (constant-acceleration extrapolation ran away)",
    )
    use_refine: bool = param(True, "run the gradient refinement after sampling", "paper")
    refine_soft_model_view: float = param(
        0.0, "weight of the differentiable soft-coverage model-view term (eq. 6) added to the refinement, "
        "so refinement and sampling optimize the same thing (0 = off, the paper)", "chosen"
    )
    refine_soft_sigma: float = param(1.0, "edge width of that term's soft coverage (pixels of the window grid)", "chosen")
    refine_keep_ratio: float | None = param(
        1.02, "keep the refined pose only when its E_opt is at most this times the sampled pose's "
        "(null: always keep it, as the paper does). Dev walk and karate, frames 0:30: the guard refused "
        "the refinement on every frame, so refine.* settings (L1 on or off) changed no result", "chosen"
    )
    keypoints: KeypointTermConfig = param(KeypointTermConfig(), "2D body keypoints beside E_opt")
    contact: ContactConfig = param(ContactConfig(), "foot contact with the ground")
    loss: LossConfig = param(LossConfig(), "tracking-loss detection")
    prediction: Literal["ar", "previous"] = param(
        "ar", "starting pose: AR(3) extrapolation of the last poses, or the previous pose", "chosen"
    )
    checkpoint_every: int = param(5, "frames between checkpoints", "chosen")

    def validate(self) -> None:
        from mocap.errors import ConfigError

        if self.refine_soft_model_view < 0 or not self.refine_soft_sigma > 0:
            raise ConfigError("refine_soft_model_view must be >= 0 and refine_soft_sigma > 0")
        if self.refine_keep_ratio is not None and not self.refine_keep_ratio > 0:
            raise ConfigError(f"refine_keep_ratio must be > 0 or null, got {self.refine_keep_ratio}")
        if self.checkpoint_every < 1:
            raise ConfigError(f"checkpoint_every must be >= 1, got {self.checkpoint_every}")
