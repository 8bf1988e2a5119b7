# Paper Fig. 14: the L1 regularizer ||chi - chi_(t-1)||_1 of the refinement's E_reg (eq. 8) on and
# off; the AR(3) term stays. Without it the refinement moves DoFs the edges barely constrain.
# Run: mocap experiment experiments/ablations/l1.yaml --out results/l1
# Cost: 2 variants x 2 takes x 100 frames = 400 tracked frames.
name: fig14_l1
note: >-
  Reproduces the paper's Fig. 14 (refinement with / without the L1 regularizer) on the synthetic
  handheld suite, dev tier (walk, karate; 100 frames at 480x270). Both variants keep the refined
  pose on every frame, as the paper does (refine_keep_ratio null). The default config's 2 % keep
  guard (refine_keep_ratio 1.02) refused every refinement on walk and karate frames 0:30, so under
  it the two variants gave identical poses.
takes:
  suite: experiments/benchmarks/handheld.yaml
  tier: dev
  names: [walk, karate]
base: experiments/configs/default.yaml
track: {frames: [0, 100], init: gt, shape: true}
variants:
  l1_on:
    label: with L1
    set: {refine.l1_weight: 1.0, refine_keep_ratio: null}
  l1_off:
    label: without L1
    set: {refine.l1_weight: 0.0, refine_keep_ratio: null}
metrics: {lost_cm: 10}
