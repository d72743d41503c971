# A third candidate for the second-generation model (issue 12). Stage c's weights were lost
# with its run folder, so this starts again from the bundled model (`--init bundled`) with
# stage b's engine (FIBA, NBA and NCAA mixed, appearance hold-out families never drawn, style
# randomisation, lens distortion on the pose-pool views) and stage c's tighter pool views
# (half the frames, re-zoomed 0.7–2.2×). FIBA's share is raised to 0.6: stage c lost on the
# FIBA tuning sets. dsr_val.json stays held out. Run from the repo root:
#   kalicalib train --config release_v3 --init bundled --out RUN --synthetic   (--resume)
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
