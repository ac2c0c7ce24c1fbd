"""Permutohedral lattice construction, on the input's device, for a whole batch."""

from egoflow.lattice.types import CloudLattice, LatticePyramid, LatticeScale

__all__ = ["CloudLattice", "LatticePyramid", "LatticeScale"]
