"""Evaluation of trained networks and baselines, apart from training: the network of a checkpoint
(loading.py), the one harness (harness.py), what `egoflow test` runs (suite.py), the diagnostics of the
pose refinement and of the ego-motion's axes, the pages of `egoflow view` and the studies' reports."""
