"""Sampling settings for the data tests, from the run schema's defaults (the samplers hold none of their own)."""

from __future__ import annotations

import dataclasses

from egoflow.data.dataset import SamplingConfig, evaluation_sampling
from egoflow.data.config import DataConfig


def sampling(**changes) -> SamplingConfig:
    """The default data section's evaluation sampling (every pair, no augmentation), with ``changes``."""
    data = DataConfig()
    return dataclasses.replace(evaluation_sampling(data.eval_num_points, data.max_depth, data.eval_seed), **changes)
