"""The fast lattice ops, dispatched by :mod:`egoflow.layers.lattice_ops`: the kernels (``kernels.py``),
the cached sparse matrices they apply (``operators.py``) and the compiled loops that build those
matrices from CPU tables (``loops.py``, numba)."""
