# A second-generation candidate, stage c (not shipped): stage b (release_v2b.yaml) continued
# with tighter views — half the frames cut from the real pose pool, re-zoomed 0.7–2.2× — as
# the hold-out fallbacks are tight crops whose keypoints the network misses.
#   kalicalib train --config release_v2c --init STAGE_B/last.pt --out RUN --synthetic
base: release_v2b.yaml
name: release_v2c
seed: 31
optim:
  epochs: 5
  lr: 1.0e-4
  lr_drop_fraction: 0.6
data:
  synthetic:
    train_frames: 1200
    pool_share: 0.5
    pool_rezoom: [0.7, 2.2]
