# Paper Fig. 15: our tracker against PoseCut (Bray et al. 2006) and Hasler et al. (2009) with 1 and
# 5 segmentation + pose-fitting rounds per frame, on the dev tier's three takes. The per-take
# curves (OUT/marker_error_<take>.png) are the paper's Fig. 15(b); the table its numbers.
# The baselines' settings are their own configs' defaults (mocap/baselines/), not default.yaml.
# Run: mocap experiment experiments/comparison.yaml --out results/comparison
# Cost: 4 variants x 3 takes x 100 frames = 1200 tracked frames; the baselines' graph cuts
# dominate (Hasler 5 rounds costs about five times Hasler 1).
name: fig15_comparison
note: >-
  Reproduces the paper's Fig. 15 (ours vs PoseCut vs Hasler et al. with 1 and 5 iterations) on the
  synthetic handheld suite, dev tier (walk, karate, shadows; 100 frames at 480x270).
takes:
  suite: experiments/benchmarks/handheld.yaml
  tier: dev
  names: [walk, karate, shadows]
base: experiments/configs/default.yaml
track: {frames: [0, 100], init: gt, shape: true}
variants:
  ours:
    label: ours
    method: ours
  posecut:
    label: PoseCut
    method: posecut
  hasler_1:
    label: Hasler et al. (1 iteration)
    method: hasler
    set: {iterations: 1}
  hasler_5:
    label: Hasler et al. (5 iterations)
    method: hasler
    set: {iterations: 5}
metrics: {lost_cm: 10}
