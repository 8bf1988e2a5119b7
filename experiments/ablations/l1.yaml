# Paper Fig. 14: the L1 regularizer ||chi - chi_(t-1)||_1 of the refinement's E_reg (eq. 8) on and
# off; the AR(3) term stays. Without it the refinement moves DoFs the edges barely constrain.
# Run: mocap experiment experiments/ablations/l1.yaml --out results/l1
# Cost: 2 variants x 2 takes x 100 frames = 400 tracked frames.
name: fig14_l1
note: >-
  Reproduces the paper's Fig. 14 (refinement with / without the L1 regularizer) on the synthetic
  handheld suite, dev tier (walk, karate; 100 frames at 480x270). The default config keeps the
  refined pose only within 2 % of the sampled pose's E_opt (refine_keep_ratio); on walk and karate,
  frames 0:30, that refused every refinement, so both variants gave the same poses. Add
  `--set refine_keep_ratio=null` (the paper: always keep it) to see what the L1 term does.
takes:
  suite: experiments/benchmarks/handheld.yaml
  tier: dev
  names: [walk, karate]
base: experiments/configs/default.yaml
track: {frames: [0, 100], init: gt, shape: true}
variants:
  l1_on:
    label: with L1
    set: {refine.l1_weight: 1.0}
  l1_off:
    label: without L1
    set: {refine.l1_weight: 0.0}
metrics: {lost_cm: 10}
