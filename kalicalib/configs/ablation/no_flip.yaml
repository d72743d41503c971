# Table 1, row 3: without random horizontal flips.
base: ../paper.yaml
name: no_flip
augment:
  flip: false
