# Stage 2 of the first-generation model: fine-tune stage 1 (release_cpu.yaml) on new
# synthetic frames (another seed) at a lower learning rate. Same network, grid, input size
# and data mix; dsr_val.json stays held out. Run from the repo root:
#   kalicalib train --config release_cpu_ft --init STAGE1/model.pt --out RUN --synthetic
base: release_cpu.yaml
name: release_cpu_ft
seed: 7
optim:
  epochs: 7
  lr: 2.5e-4
