# The lattice of the moved cloud keeps the graph of the positions (train.refine.lattice_gradient).
extends: studies/gradient_path/base
train:
  refine:
    lattice_gradient: true
