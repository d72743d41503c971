# Table 1, "Nie et al. - keypoints only": uniform grid, no rims, same training otherwise
# (the paper's reimplementation without homography refinement).
base: ../paper.yaml
name: nie_et_al
ablation_label: Nie et al. - keypoints only
grid:
  sampling: uniform
  with_rims: false
