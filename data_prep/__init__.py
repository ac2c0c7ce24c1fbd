"""Raw dataset formats and their conversion into the egoflow HDF5 pair store.

This package never imports :mod:`egoflow`; what both need (the error types, presets, config schemas)
is in :mod:`base`.
"""
