# A second-generation candidate, stage a (not shipped; docs/MODEL.md): the first-generation
# model fine-tuned on the engine with FIBA, NBA and NCAA courts mixed, the appearance hold-out
# families never drawn (appearance: train), style randomisation on, lens distortion on the
# pose-pool views too. dsr_val.json stays held out. Run from the repo root:
#   kalicalib train --config release_v2 --init FIRST_GENERATION.pt --out RUN --synthetic
base: release_cpu.yaml
name: release_v2
seed: 23
augment:
  style: true
optim:
  epochs: 12
  lr: 1.5e-4
data:
  synthetic:
    courts: {fiba: 0.5, nba: 0.25, ncaa: 0.25}
    pool_lens: true
