# The gradient path study (docs/evidence/gradient_path.md): learning checks, each setting run with both paths
# through the moved cloud's lattice; the divergence guard off, so a run that climbs is a result, not an abort.
train:
  divergence_factor: null
