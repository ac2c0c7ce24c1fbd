"""Bilateral convolution layers on the permutohedral lattice (splat, blur, slice, correlation).

:mod:`.bcl` ``DownBCL`` / ``UpBCL``; :mod:`.corr` ``CorrBCL``; :mod:`.lattice_ops` the splat, blur and
slice dispatch, over :mod:`.fast` and the naive oracle :mod:`.lattice_ops_naive`; :mod:`.published_weights`
the published checkpoints' layer widths.
"""
