"""Permutohedral lattice construction, on the input's device, for a whole batch."""

from egoflow.lattice.build import DEFAULT_MODE, MODES, build_lattice
from egoflow.lattice.offsets import neighbor_offsets, num_taps
from egoflow.lattice.packing import KeyPacker, LatticeRangeError
from egoflow.lattice.scales import PAPER_SCALES, ScaleSpec, ScaleTable
from egoflow.lattice.simplex import elevate, elevation_matrix, enclosing_simplex, expected_std
from egoflow.lattice.types import CloudLattice, LatticePyramid, LatticeScale

__all__ = [
    "CloudLattice", "LatticePyramid", "LatticeScale",
    "build_lattice", "DEFAULT_MODE", "MODES",
    "neighbor_offsets", "num_taps",
    "KeyPacker", "LatticeRangeError",
    "PAPER_SCALES", "ScaleSpec", "ScaleTable",
    "elevate", "elevation_matrix", "enclosing_simplex", "expected_std",
]
