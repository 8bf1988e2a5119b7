# The synthetic handheld benchmark (issue 4): real CMU motions on a seeded anny actor, filmed by
# 1-3 handheld phone cameras, with ground truth. Every take is deterministic (its seed).
# Generate a tier:  mocap synth --suite experiments/benchmarks/handheld.yaml --tier dev --out takes/dev
# Costs per tier on the project's 2-core CPU: experiments/benchmarks/README.md.
motion_dir: ../../../shared/data/motions    # relative to this file; $MOCAP_MOTIONS overrides

defaults:
  fps: 60
  width: 960
  height: 540
  cameras: 2
  separation: 15
  distance: 3.5
  light: steady
  crf: 23

takes:
  walk:      {motion: 02_02_walk.bvh, seed: 401, frames: 300}                      # clip 149 frames at 60 fps: looped
  run:       {motion: 09_02_run.bvh, seed: 402, frames: 150, distance: 4.5}        # clip 65 frames: looped
  jump:      {motion: 16_01_jump.bvh, seed: 403, frames: 160, separation: 10}
  backflip:  {motion: 87_04_backflip.bvh, seed: 404, frames: 108, distance: 4.5, separation: 20}  # the whole clip
  karate:    {motion: 135_10_karate.bvh, seed: 405, frames: 240, start: 1.0, separation: 5}  # the 5-degree take
  dance:     {motion: 05_02_dance.bvh, seed: 406, frames: 300, separation: 25}
  turn:      {motion: 16_29_turn.bvh, seed: 407, frames: 141, separation: 12}      # the whole clip
  kick:      {motion: 10_03_kick.bvh, seed: 408, frames: 181, separation: 30}
  shadows:   {motion: 02_02_walk.bvh, seed: 409, frames: 240, cameras: 3, separation: 20,
              light: changing, shadows: true}                                       # the paper's Fig. 13 case
  builtin_walk: {motion: builtin, seed: 400, frames: 150}                           # works without shared data

tiers:
  small:
    note: tests and CI, at most 30 frames at 480x270
    takes: [builtin_walk, shadows]
    width: 480
    height: 270
    max_frames: 30
    max_offset: 10
  dev:
    note: ablations on the 2-core CPU, at most 100 frames at 480x270
    takes: [walk, karate, shadows]
    width: 480
    height: 270
    max_frames: 100
    max_offset: 20
  full:
    note: the benchmark
    takes: [walk, run, jump, backflip, karate, dance, turn, kick, shadows]
