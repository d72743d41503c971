# The 960×540 GPU stage: the bundled model (`--init bundled`) fine-tuned at the paper's input
# size with release_v3's engine (FIBA / NBA / NCAA 0.6 / 0.2 / 0.2, the appearance hold-out
# families never drawn, style randomisation, lens distortion on the pose-pool views, half the
# frames from the training pose pool re-zoomed 0.7–2.2×, flipped). Run by the wall-clock
# driver benchmarks/gpu/train_960.py (docs in benchmarks/gpu/README.md), which streams
# `train_frames`-item epochs per DataLoader worker, validates on its own tuning-style sets
# and stops itself before its time limit; `optim.epochs` is unused there.
base: release_v3.yaml
name: release_gpu960
seed: 47
input_size: [960, 540]
targets:
  radius_hm: 2.5             # the paper's 10 px disk at 960×540
optim:
  batch_size: 32             # the driver's largest probe size (the renderer is the bottleneck)
  lr: 2.0e-4                 # batch 32 against release_v3's 4: √8 × 1e-4, rounded down
  lr_drop_fraction: 0.6      # of the training time budget
  lr_drop_factor: 0.1
run:
  num_workers: 15            # 16 cores: 15 render, one feeds the GPU
  amp: bf16
  channels_last: true
  deterministic: false       # cuDNN autotuning on: the input size never changes
  threads: 4
data:
  synthetic:
    train_frames: 1200       # items per worker epoch
    val_frames: 0            # the driver's validation sets replace the engine's
    arena_pool: 32
