# A second-generation candidate, stage b (not shipped): stage a (release_v2.yaml) continued on
# new frames (another seed) with fewer frames per epoch and the learning-rate drop after 4 of
# 7 epochs.
#   kalicalib train --config release_v2b --init STAGE_A/last.pt --out RUN --synthetic
base: release_v2.yaml
name: release_v2b
seed: 29
optim:
  epochs: 7
  lr: 1.0e-4
  lr_drop_fraction: 0.6
data:
  synthetic:
    train_frames: 1200
