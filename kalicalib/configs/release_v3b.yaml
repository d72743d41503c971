# release_v3's shipped epoch continued on new frames (another seed) at half the learning
# rate (not shipped: judged by the tuning-set rule of docs/MODEL.md).
#   kalicalib train --config release_v3b --init V3_RUN/model.pt --out RUN --synthetic   (--resume)
base: release_v3.yaml
name: release_v3b
seed: 41
optim:
  epochs: 7
  lr: 5.0e-5
  lr_drop_fraction: 0.6
