# The lattice of the moved cloud a constant of the positions (the default, as the authors' code).
extends: studies/gradient_path/base
