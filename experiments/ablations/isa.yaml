# Paper Fig. 12: hierarchical interacting simulated annealing followed by the gradient refinement
# against gradient refinement alone (the sampler off: each frame starts from the AR(3) prediction
# and is only refined on the image edges).
# Run: mocap experiment experiments/ablations/isa.yaml --out results/isa
# Cost: 2 variants x 2 takes x 100 frames = 400 tracked frames (refinement-only frames are cheap).
name: fig12_isa
note: >-
  Reproduces the paper's Fig. 12 (ISA + refinement vs refinement only) on the synthetic handheld
  suite, dev tier (walk, karate; 100 frames at 480x270).
takes:
  suite: experiments/benchmarks/handheld.yaml
  tier: dev
  names: [walk, karate]
base: experiments/configs/default.yaml
track: {frames: [0, 100], init: gt, shape: true}
variants:
  isa_refine:
    label: ISA + refinement
    set: {sampler.enabled: true, use_refine: true}
  refine_only:
    label: refinement only
    set: {sampler.enabled: false, use_refine: true}
metrics: {lost_cm: 10}
