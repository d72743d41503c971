# Table 1, row 4: uniform grid rows (Nie et al.'s sampling) instead of perspective-aware.
base: ../paper.yaml
name: uniform_grid
grid:
  sampling: uniform
