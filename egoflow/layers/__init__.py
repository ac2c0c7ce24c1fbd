"""Bilateral convolution layers on the permutohedral lattice (splat, blur, slice, correlation)."""
