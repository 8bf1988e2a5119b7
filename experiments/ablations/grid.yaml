# The background grid size (paper section 3.2: 16x16 cells of two triangles, "10 to 20 behave
# alike"): 10x10, 16x16 and 20x20.
# Run: mocap experiment experiments/ablations/grid.yaml --out results/grid
# Cost: 3 variants x 1 take x 100 frames = 300 tracked frames.
name: background_grid
note: >-
  The paper's claim that background grids of 10x10 to 20x20 cells behave alike (section 3.2), on
  the synthetic 'walk' take, dev tier (100 frames at 480x270).
takes:
  suite: experiments/benchmarks/handheld.yaml
  tier: dev
  names: [walk]
base: experiments/configs/default.yaml
track: {frames: [0, 100], init: gt, shape: true}
variants:
  grid10: {label: 10x10 grid, set: {background.grid: 10}}
  grid16: {label: 16x16 grid, set: {background.grid: 16}}
  grid20: {label: 20x20 grid, set: {background.grid: 20}}
metrics: {lost_cm: 10}
