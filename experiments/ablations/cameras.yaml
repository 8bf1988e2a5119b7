# The number of cameras: 1, 2 and 3 of the suite's three-camera take ('shadows': changing light,
# cast shadows, cameras 20 degrees apart), the first N cameras by name. The paper's point is that
# two or three handheld cameras are enough; one camera leaves depth to the prior.
# Run: mocap experiment experiments/ablations/cameras.yaml --out results/cameras
# Cost: 3 variants x 1 take x 100 frames (1 + 2 + 3 camera-frames each).
name: cameras
note: >-
  Accuracy against the number of cameras (1 / 2 / 3) on the synthetic three-camera 'shadows'
  take, dev tier (100 frames at 480x270).
takes:
  suite: experiments/benchmarks/handheld.yaml
  tier: dev
  names: [shadows]
base: experiments/configs/default.yaml
track: {frames: [0, 100], init: gt, shape: true}
variants:
  cam1: {label: 1 camera, track: {cameras: 1}}
  cam2: {label: 2 cameras, track: {cameras: 2}}
  cam3: {label: 3 cameras (all)}
metrics: {lost_cm: 10}
