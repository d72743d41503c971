# Stage 3 of the first-generation model (its released weights): stage 2 (release_cpu_ft.yaml)
# fine-tuned again on new frames (another seed) at a lower learning rate. Run from the repo root:
#   kalicalib train --config release_cpu_ft2 --init STAGE2/model.pt --out RUN --synthetic
base: release_cpu_ft.yaml
name: release_cpu_ft2
seed: 11
optim:
  lr: 1.0e-4
