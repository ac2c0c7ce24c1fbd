"""Permutohedral lattice construction, on the input's device, for a whole batch.

:mod:`.build` ``build_lattice``; :mod:`.types` the lattices it returns; :mod:`.scales` the scale
table; :mod:`.simplex` elevation and the enclosing simplex; :mod:`.offsets` neighbour taps;
:mod:`.packing` integer keys; :mod:`.hashing` the compiled CPU loops.
"""
