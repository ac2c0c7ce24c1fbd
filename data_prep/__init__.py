"""Raw dataset formats and their conversion into the egoflow HDF5 pair store.

This package never imports the network code in :mod:`egoflow`.
"""
