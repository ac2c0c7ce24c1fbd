"""Bilateral convolution layers on the permutohedral lattice (splat, blur, slice, correlation)."""

from egoflow.layers.bcl import DownBCL, TapStack, UpBCL
from egoflow.layers.corr import CorrBCL
from egoflow.layers.lattice_ops import blur, slice_features, splat
from egoflow.layers.lattice_ops_naive import gather_rows
from egoflow.layers.published_weights import ReferenceStateDictError, reference_widths

__all__ = ["CorrBCL", "DownBCL", "ReferenceStateDictError", "TapStack", "UpBCL",
           "blur", "gather_rows", "reference_widths", "slice_features", "splat"]
