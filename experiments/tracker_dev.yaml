# Issue 6's measurement: our tracker on the dev tier with true cameras, appearance models from the
# first frame and the true pose at frame 0, once with the true actor shape and once with anny's
# template shape (the harder, more honest case). Per take: mean / max marker error, frames lost
# (> 10 cm), seconds per frame by stage (each run's result/timing.json).
# Run: mocap experiment experiments/tracker_dev.yaml --out results/tracker_dev --workers 2
#      (--variants true_shape first when time is short: the runs are cached, a re-run adds the rest)
# Cost: 2 variants x 3 takes x 100 frames = 600 tracked frames, about 2 h on the 2-core CPU.
name: tracker_dev
note: >-
  Issue 6's table: our tracker (default config) on the synthetic handheld suite, dev tier (walk,
  karate: 2 cameras; shadows: 3 cameras, changing light; 100 frames at 480x270), true cameras,
  true frame-0 pose, true or template shape.
takes:
  suite: experiments/benchmarks/handheld.yaml
  tier: dev
  names: [walk, karate, shadows]
base: experiments/configs/default.yaml
track: {frames: [0, 100], init: gt, shape: true}
variants:
  true_shape:
    label: ours, true shape
  template_shape:
    label: ours, template shape
    track: {shape: default}
metrics: {lost_cm: 10}
