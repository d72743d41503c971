# The bundled second-generation model: every weight from the first-generation model, the
# engine with FIBA, NBA and NCAA courts mixed 0.6 / 0.2 / 0.2, the appearance hold-out
# families never drawn, style randomisation, lens distortion on the pose-pool views, and half
# the frames cut from the real pose pool re-zoomed 0.7–2.2×. dsr_val.json stays held out.
# Run from the repo root (the first-generation weights: git show 6cd50ea:kalicalib/assets/model.pt):
#   kalicalib train --config release_v3 --init FIRST_GENERATION.pt --out RUN --synthetic   (--resume)
base: release_v2b.yaml
name: release_v3
seed: 37
optim:
  epochs: 7
  lr: 1.0e-4
  lr_drop_fraction: 0.6
data:
  synthetic:
    courts: {fiba: 0.6, nba: 0.2, ncaa: 0.2}
    train_frames: 1200
    pool_share: 0.5
    pool_rezoom: [0.7, 2.2]
