# The number of particles of the hierarchical ISA: N = 2n + P per stage of n DoFs; the paper's
# P is 40. Fewer particles are faster and less accurate; the table's s/frame column shows the cost.
# Run: mocap experiment experiments/ablations/particles.yaml --out results/particles
# Cost: 3 variants x 1 take x 100 frames = 300 tracked frames (P = 80 about twice P = 40).
name: isa_particles
note: >-
  Accuracy and cost against the number of ISA particles (P in N = 2n + P: 10, 40 = the paper's,
  80) on the synthetic 'walk' take, dev tier (100 frames at 480x270).
takes:
  suite: experiments/benchmarks/handheld.yaml
  tier: dev
  names: [walk]
base: experiments/configs/default.yaml
track: {frames: [0, 100], init: gt, shape: true}
variants:
  p10: {label: P = 10, set: {sampler.isa.extra_particles: 10}}
  p40: {label: P = 40 (paper), set: {sampler.isa.extra_particles: 40}}
  p80: {label: P = 80, set: {sampler.isa.extra_particles: 80}}
metrics: {lost_cm: 10}
