# release_v3b's best epoch continued three epochs on new frames (another seed) at half its
# learning rate (not shipped: judged by the tuning-set rule of docs/MODEL.md).
#   kalicalib train --config release_v3c --init V3B_RUN/model.pt --out RUN --synthetic   (--resume)
base: release_v3b.yaml
name: release_v3c
seed: 43
optim:
  epochs: 3
  lr: 2.5e-5
  lr_drop_fraction: 0.6
