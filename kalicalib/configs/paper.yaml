# The paper's recipe (KaliCalib, MMSports 2022, §3–§4.2): 960×540 input, AdamW 1e-4,
# lr ÷10 after 2/3 of 500 epochs, batch 2, α = 1000 / 1, perspective-aware 13×7 grid + rims,
# flip p = 0.5, colour jitter (0.7, 0.5, 0.5, 0.5), ImageNet-pretrained encoder.
name: paper
seed: 0
input_size: [960, 540]
net:
  width: 64
  dilation: 2
  output_stride: 32          # dilated stages keep their stride (the released code); see NetConfig
  nonlocal_stages: [3, 4]
  nonlocal_position: end
  nonlocal_key_pool: 1
  pretrained: imagenet       # or a path to resnet18-f37072fd.pth when offline
grid:
  court: fiba
  cols: 13
  rows: 7
  sampling: perspective
  first_gap_cm: 175.0
  with_rims: true
augment:
  flip: true
  flip_probability: 0.5
  color_jitter: true
  brightness: 0.7
  contrast: 0.5
  saturation: 0.5
  hue: 0.5
targets:
  radius_hm: 2.5             # the paper's 10 px disk at 960×540
loss:
  keypoint_weight: 1000.0
  background_weight: 1.0
optim:
  lr: 1.0e-4
  weight_decay: 0.01
  batch_size: 2              # per process
  epochs: 500
  lr_drop_fraction: 0.6666667
  lr_drop_factor: 0.1
run:
  val_every: 10
  num_workers: 2
  amp: auto                  # CUDA only: bf16 where supported, else fp16
  channels_last: true        # CUDA only
  tensorboard: auto
  deterministic: true
  mean_camera_samples: 200
