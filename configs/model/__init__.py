"""Model presets: channel widths, lattice scales, variant and pose iterations (see egoflow.models.widths)."""
