# Table 1, row 2: the paper's recipe without colour jittering.
base: ../paper.yaml
name: no_color_jitter
augment:
  color_jitter: false
