# A small run that finishes on a laptop CPU in minutes: 192×108 input, a narrow network
# (width 16, ~0.9 M parameters, no ImageNet weights), 20 epochs. For smoke tests and demos,
# not for results.
base: paper.yaml
name: cpu_small
input_size: [192, 108]
net:
  width: 16
  pretrained: null
targets:
  radius_hm: 1.5
optim:
  batch_size: 4
  epochs: 20
  lr: 1.0e-3
run:
  val_every: 5
  num_workers: 0
  val_max_items: 32
  mean_camera_samples: 32
  threads: 2
