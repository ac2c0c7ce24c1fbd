"""What egoflow and egoflow.data_prep both build on: the one-line error type, preset loading and strict config schemas.

Imports neither of them (nor torch), so `egoflow.data_prep` needs nothing of the network package.
"""
