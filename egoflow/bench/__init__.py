"""Benchmarks run by `egoflow bench NAME`. Each module exposes ``run(**options)``.

Every benchmark prints its figures beside a baseline measured in the same run
(or the reference's published figure for this machine kind) and the ratio.
"""
