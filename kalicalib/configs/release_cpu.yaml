# The first-generation model, stage 1, trained on 2 CPU cores in about 80 minutes: the paper's
# architecture (ResNet-18, dilation 2, non-local blocks, 94 channels) at 480×272 input,
# from scratch (ImageNet weights cannot be downloaded here), on synthetic frames: the pose
# sampler plus real poses of ../shared/data/poses/dsr_val_2022-04.json (flipped, re-zoomed).
# dsr_val.json is held out for the evaluation in docs/MODEL.md. Run from the repo root.
base: paper.yaml
name: release_cpu
input_size: [480, 272]
net:
  pretrained: null
targets:
  radius_hm: 2.5
optim:
  batch_size: 4
  epochs: 10
  lr: 5.0e-4
run:
  val_every: 1
  num_workers: 1
  val_max_items: 64
  mean_camera_samples: 200
  threads: 2
data:
  synthetic:
    train_frames: 1500
    val_frames: 64
    arena_pool: 32
    poses: ../shared/data/poses/dsr_val_2022-04.json
    pool_share: 0.3
    pool_flip: true
    pool_rezoom: [0.7, 1.4]
