# Table 1, row 5: no basket localisation (92 output channels: 91 grid + background).
base: ../paper.yaml
name: no_rims
grid:
  with_rims: false
