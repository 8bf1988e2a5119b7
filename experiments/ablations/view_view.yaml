# Paper Fig. 13: the view-view consistency term (eq. 7) on and off, on the suite's changing-light
# take with three cameras about 20 degrees apart and cast shadows ('shadows', the suite's Fig. 13
# case). The project's default has the term off (measured on steady light, see
# mocap/track/config.py PAPER_OVERRIDES); this file measures it where the paper says it helps.
# Run: mocap experiment experiments/ablations/view_view.yaml --out results/view_view
# Cost: 2 variants x 1 take x 100 frames x 3 cameras = 200 tracked frames.
name: fig13_view_view
note: >-
  Reproduces the paper's Fig. 13 (view-view term on / off, lambda 0.3) on the synthetic 'shadows'
  take: changing light, cast shadows, 3 cameras 20 degrees apart; dev tier, 100 frames at 480x270.
takes:
  suite: experiments/benchmarks/handheld.yaml
  tier: dev
  names: [shadows]
base: experiments/configs/default.yaml
track: {frames: [0, 100], init: gt, shape: true}
variants:
  vv_off:
    label: without view-view
    set: {energy.use_view_view: false}
  vv_on:
    label: with view-view (lambda 0.3)
    set: {energy.use_view_view: true, energy.lambda_vv: 0.3}
metrics: {lost_cm: 10}
