# The paper's settings (Wang et al., TVCG 2017), every number named.
# Use: mocap track TAKE --config experiments/configs/paper.yaml --out OUT
# [paper] = the paper's number; [chosen] = left open by the paper and chosen here.
seed: 0  # [chosen] seed of every random choice (same seed, same result)
device: auto  # [chosen] where the tensors live
body:  # character model
  triangles: 5000  # [paper] triangles of the decimated anny mesh (~5000 in the paper)
keyframes:  # key frames of the appearance models (first frame by default)
  count: 1  # [chosen] key frames spread uniformly over the take (1 to 5)
  frames: [0]  # [chosen] explicit key frame indices; overrides count when not empty
background:  # background grid models (eq. 3 capped near 3 sigma)
  grid: 16  # [paper] grid cells per image side (two triangles a cell); 10 to 20 behave alike
  clusters: 5  # [paper] K of the per-triangle K-means
  tau: 1.0  # [paper] cap of the colour distance of eq. (3)
  cov_eps: 0.001  # [chosen] added to each covariance's diagonal (colours in [0, 1]); std ~0.03
  min_pixels_per_cluster: 10  # [chosen] a triangle with n pixels gets min(K, n // this) clusters
  min_pixels: 3  # [chosen] triangles with fewer background pixels get no model (distance tau)
  kmeans_iters: 10  # [chosen] Lloyd iterations of the K-means
  max_samples: 1500  # [chosen] random pixels per triangle used for fitting (speed)
  distance_scale: 1.0  # [paper] divides eq. (3)'s quadratic form; keep equal for background and foreground
  mask_dilate: 3  # [chosen] pixels the character mask grows by before fitting (its blurred edge)
  seed: 0  # [chosen] seed of the pixel subsampling
use_background: true  # [paper] with a background model (off: psi_b = tau, Fig. 11 baseline)
warp:  # as-similar-as-possible background warping
  features: sift  # [chosen] feature detector: 'sift', 'orb' or 'klt' (corners + pyramidal LK)
  max_features: 3000  # [chosen] features detected per frame
  ratio: 0.8  # [chosen] Lowe ratio test for descriptor matches
  ransac_threshold: 3.0  # [chosen] RANSAC reprojection threshold of the homography, pixels
  similarity_weight: 0.5  # [chosen] weight of the shape-preservation term per triangle corner
  prior_weight: 0.05  # [chosen] weight pulling each vertex toward the homography pre-warp
  min_matches: 8  # [chosen] fewer inlier matches: no warp (identity), flagged in the result
  max_planes: 3  # [chosen] sequential RANSAC homographies whose inliers are kept (parallax)
  mask_dilate: 7  # [chosen] pixels the character masks grow by before feature detection
foreground:  # per-triangle foreground models (eq. 3 capped near 3 sigma)
  clusters: 5  # [paper] K of the per-triangle K-means
  tau: 1.0  # [paper] cap of the colour distance of eq. (3); also the cost of unseen triangles
  cov_eps: 0.001  # [chosen] added to each covariance's diagonal (colours in [0, 1])
  min_pixels_per_cluster: 5  # [chosen] a triangle with n pixels gets min(K, n // this) clusters
  min_pixels: 2  # [chosen] triangles seen in fewer pixels get no model
  kmeans_iters: 10  # [chosen] Lloyd iterations of the K-means
  max_samples: 1500  # [chosen] random pixels per (camera, triangle) used for fitting
  distance_scale: 1.0  # [paper] divides eq. (3)'s quadratic form; keep equal for background and foreground
  boundary_margin: 1  # [chosen] silhouette pixels dropped (mixed with the background), in pixels
  seed: 0  # [chosen] seed of the pixel subsampling
energy:  # E_opt terms and weights (view-view off: see PAPER_OVERRIDES)
  use_model_view: true  # [paper] include the model-view term, eq. (6)
  use_view_view: true  # [paper] include the view-view term, eq. (7)
  weight_model_view: 1.0  # [paper] weight of sum_m E_mv
  lambda_vv: 0.3  # [paper] weight lambda of sum_(m,n) E_vv
  model_view: paper  # [chosen] model-view implementation (registry name)
  view_view: paper  # [chosen] view-view implementation: 'paper' or 'colour_only' (no geodesic test)
  extra_terms: {}  # [chosen] further registered terms, name -> weight
  background: grid  # [paper] 'grid': psi_b from the background model; 'none': psi_b = tau (Fig. 11)
  tau: 1.0  # [paper] cap of every colour distance
  geodesic_hops: 5  # [paper] view-view: triangles within this many hops are the same surface
  geodesic_adjacency: edge  # [chosen] hops across shared 'edge's or shared 'vertex'es
window:  # bounding rectangles and pixel stride
  margin: 0.2  # [chosen] rectangle grows by this fraction of its size on each side
  min_margin_px: 12  # [chosen] at least this many pixels of margin on each side
  stride: 2  # [chosen] pixel stride of the energy (1 = every pixel, the paper)
  use_flow: true  # [paper] shift the rectangle by the mean optical flow of the character
  flow_points: 150  # [chosen] projected mesh vertices tracked by pyramidal LK for the mean flow
sampler:  # hierarchical ISA
  enabled: true  # [paper] run ISA (off: gradient refinement only, the paper's Fig. 12 baseline)
  isa:  # annealing, resampling and mutation settings (spreads sized to 60 fps inter-frame motion)
    iterations: 25  # [paper] annealing iterations per stage (one batched energy call each)
    extra_particles: 40  # [paper] P in N = 2n + P particles for a stage of n DoFs
    schedule: adaptive  # [chosen] 'adaptive': beta_k from a target ESS/N; 'polynomial': beta0 * (k+1)^b
    target_ess: 0.3  # [chosen] adaptive schedule: ESS/N the weights of every iteration keep
    monotone_beta: true  # [chosen] adaptive schedule: never let beta_k fall below beta_(k-1)
    beta0: 1.0  # [chosen] polynomial schedule: beta of the first iteration (1 / energy units)
    beta_exponent: 0.7  # [chosen] polynomial schedule: exponent b of (k+1)^b
    resampling: systematic  # [chosen] how replaced particles are drawn in the selection step
    mutation_factor: 0.6  # [chosen] c: mutation covariance = c * sample covariance + floor
    floor_fraction: 0.05  # [chosen] std floor of the mutation per DoF, as a fraction of its initial spread
    limit_mode: reflect  # [chosen] how moves beyond a joint limit come back
    keep_start: true  # [chosen] particle 0 of the initial set is the start pose itself
    estimate: weighted_mean  # [paper] result: weighted mean of the last set (paper) or the best particle seen
    spread_translation: 0.02  # [chosen] initial std of the global translation DoFs (metres)
    spread_global_rotation: 0.03  # [chosen] initial std of the global rotation DoFs (radians)
    spread_joint: 0.06  # [chosen] initial std of every joint angle (radians)
    stage_spread_scale: {}  # [chosen] per-stage factor on the initial spreads, stage -> factor
  partition: {left_arm: [l_clavicle, l_shoulder, l_elbow, l_wrist], left_leg: [l_hip, l_knee, l_ankle], right_arm: [r_clavicle, r_shoulder, r_elbow, r_wrist], right_leg: [r_hip, r_knee, r_ankle], torso: [root, spine, neck]}  # [paper] stages in order: name -> DoF names or prefixes (global+torso first)
  render_static_once: true  # [chosen] limb stages: rasterize the unmoved body once, only the limb per particle (exact)
  prior_weight: 0.0  # [chosen] weight of a Gaussian pull toward the predicted pose in the sampled energy, in units of the initial spreads (0 = the paper: no prior in E_opt)
refine:  # gradient refinement, eqs. (8)-(10); AR(3) damped (constant-acceleration extrapolation ran away)
  lambda_reg: 3.0  # [paper] lambda_reg of eq. (8), the weight of E_reg
  l1_weight: 1.0  # [chosen] weight of ||chi - chi_(t-1)||_1 inside E_reg
  ar_weight: 1.0  # [chosen] weight of the distance to the AR prediction inside E_reg
  ar_coeffs: [1.6, -0.6, 0.0]  # [chosen] AR(3) coefficients of chi_(t-1), chi_(t-2), chi_(t-3) (3,-3,1: constant acceleration)
  l2_squared: true  # [chosen] squared (true) or plain Euclidean norm to the AR prediction
  solver: shooting  # [paper] 'shooting': Gauss-Newton + L1 coordinate descent (paper); 'adam' / 'lbfgs': autograd
  outer_iterations: 5  # [chosen] correspondence search + solve rounds
  sweeps: 100  # [chosen] shooting: coordinate-descent passes per round at most
  tol: 1.0e-07  # [chosen] stop when no DoF moves more than this (radians / metres)
  damping: 0.001  # [chosen] shooting: Levenberg-Marquardt damping, fraction of diag(J^T J)
  max_halvings: 8  # [chosen] shooting: step halvings until E decreases, then the round fails
  torch_steps: 30  # [chosen] adam / lbfgs: optimizer steps per round
  adam_lr: 0.005  # [chosen] adam: learning rate (radians / metres per step)
  lbfgs_lr: 1.0  # [chosen] lbfgs: learning rate (strong Wolfe line search)
  distance_scale: 100.0  # [chosen] E_data: point-ray distances are multiplied by this (100: centimetres)
  data_reduction: mean  # [chosen] E_data: mean or sum over the matches
  min_matches: 10  # [chosen] below this many matches the pose is left as it is
  window: 15.0  # [chosen] edge search: +-pixels along the outline normal
  search_step: 0.5  # [chosen] edge search: sample spacing along the normal (pixels)
  max_angle_deg: 45.0  # [chosen] edge search: largest angle between image gradient and normal
  inner_offset: 3.0  # [chosen] edge search: pixels inside the outline where colours are compared
  colour_sigma: 0.2  # [chosen] edge search: colour difference scale (RGB in [0, 1])
  w_orient: 1.0  # [chosen] edge search: weight of the orientation agreement
  w_colour: 1.0  # [chosen] edge search: weight of the colour agreement
  w_dist: 0.5  # [chosen] edge search: penalty on the offset (fraction of the window)
  canny_low: 40.0  # [chosen] Canny lower hysteresis threshold (grey 0-255)
  canny_high: 120.0  # [chosen] Canny upper hysteresis threshold (grey 0-255)
  blur_sigma: 1.0  # [chosen] Gaussian blur before Canny and the gradient (pixels)
  use_extra_energy: true  # [chosen] add the caller's extra_energy term when one is given
  extra_weight: 1.0  # [chosen] weight of the extra term
  extra_hessian: true  # [chosen] shooting: model the extra term by its autograd Hessian (else its gradient only)
use_refine: true  # [paper] run the gradient refinement after sampling
refine_soft_model_view: 0.0  # [chosen] weight of the differentiable soft-coverage model-view term (eq. 6) added to the refinement, so refinement and sampling optimize the same thing (0 = off, the paper)
refine_soft_sigma: 1.0  # [chosen] edge width of that term's soft coverage (pixels of the window grid)
refine_keep_ratio: null  # [paper] keep the refined pose only when its E_opt is at most this times the sampled pose's (null: always keep it, as the paper does). Dev walk and karate, frames 0:30: the guard refused the refinement on every frame, so refine.* settings (L1 on or off) changed no result
keypoints:  # 2D body keypoints beside E_opt
  weight: 0.0  # [chosen] weight of the keypoint reprojection term (mocap.energy.keypoints) added to E_opt in sampling and refinement; needs the keypoints extra (0 = off, the paper's purely generative energy). Walk, dev tier, frames 0:40: 0 -> 8.37 cm mean marker error, 16 frames lost; 0.05 -> 4.55 cm, 3 lost; 0.15 -> 4.10 cm, 0 lost
  sigma: 0.02  # [chosen] residual scale as a fraction of the image height (5.4 px at 270 rows)
  offsets: true  # [chosen] fit one rest-space offset per model keypoint at the key frames (known poses) so the term pulls toward where the detector puts this actor's joints, not anny's regressor's (mocap.energy.keypoint_offsets)
  offset_prior: 0.05  # [chosen] metres: ridge scale of those offsets (unseen components stay 0)
  min_confidence: 0.3  # [chosen] detections below this visibility are not used
  model_complexity: 1  # [chosen] BlazePose model: 0 lite, 1 full, 2 heavy
contact:  # foot contact with the ground
  weight: 0.0  # [chosen] weight of the foot-contact term in sampling and refinement (0 = off, the paper). Pins a foot on the ground where it was put down. Off by default: on the 5-degree karate take (dev tier) the body slid up to 15 cm along the viewing direction with both feet on the floor, but weight 0.01 left the error where it was (frames 45-64: 5-15 cm either way)
  height_margin: 0.03  # [chosen] metres above the key frame's standing ankle height still on the ground
  max_speed: 0.02  # [chosen] metres per frame a foot in contact may move (above: it is stepping)
  scale: 0.01  # [chosen] metres of horizontal slide at which the term's cost turns from quadratic to linear
loss:  # tracking-loss detection
  enabled: true  # [chosen] judge each frame and re-initialize lost ones
  reference: anchored  # [chosen] energy level a frame is judged against: 'anchored' = the median of the first `history` tracked frames, kept (slow drift raises E_opt with the error: a running median follows it and never fires); 'running' = the median of the last `history` frames
  signal: appearance  # [chosen] what a frame is judged by: 'appearance' = E_opt alone (model-view, view-view), 'total' = the sampled energy with the keypoint term and the prior. Walk, dev tier, 100 frames: 'total' judged most frames after frame 20 lost, as detection noise raised the keypoint term, at a 4-6 cm joint error throughout
  energy_ratio: 1.2  # [chosen] lost when the signal exceeds the reference level by this factor
  history: 10  # [chosen] frames in the reference median
  max_jump: 0.15  # [chosen] metres: a re-initialization candidate whose COCO keypoints lie farther than this from the predicted pose's, on average, is not kept (a body does not jump between frames; walk, dev tier, frame 61: a fit to a bad detection, turned about the pelvis, was 27 cm away and scored lower than the truth; kept recoveries were 4-6 cm away)
  reinit_spread: 2.5  # [chosen] spread multiplier of the re-initialization's wider sampling
  keypoints: never  # [chosen] re-initialization also samples around the pose fitted to body keypoints (MediaPipe in every view, triangulation, IK); kept only where E_opt is lower. 'auto' = when the keypoints extra is installed, 'always' = an error without it, 'never' = wide sampling only
  wide_with_keypoints: false  # [chosen] also run the wide sampling when a keypoint proposal exists (walk, dev tier: it was kept in none of 44 lost frames, and costs one more ISA run per lost frame)
prediction: ar  # [chosen] starting pose: AR(3) extrapolation of the last poses, or the previous pose
checkpoint_every: 5  # [chosen] frames between checkpoints
