# Paper Fig. 11: the background model. Without one (psi_b = tau everywhere), with the grid models
# built from one key frame, and from two key frames (frames 0 and 50, their poses from the ground
# truth: init gt). The background models matter most where the actor's colours resemble the scene.
# Run: mocap experiment experiments/ablations/background.yaml --out results/background
# Cost: 3 variants x 2 takes x 100 frames = 600 tracked frames (dev tier, 480x270).
name: fig11_background
note: >-
  Reproduces the paper's Fig. 11 (background model: none / 1 key frame / 2 key frames) on the
  synthetic handheld suite, dev tier (walk, karate; 100 frames at 480x270).
takes:
  suite: experiments/benchmarks/handheld.yaml
  tier: dev
  names: [walk, karate]
base: experiments/configs/default.yaml
track: {frames: [0, 100], init: gt, shape: true}
variants:
  none:
    label: no background model
    set: {use_background: false, energy.background: none}
  one_key_frame:
    label: 1 key frame
    set: {keyframes.frames: [0]}
  two_key_frames:
    label: 2 key frames
    set: {keyframes.frames: [0, 50]}
metrics: {lost_cm: 10}
