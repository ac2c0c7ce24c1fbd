"""YAML presets shipped with egoflow (model sizes, lattice scales, schedules, experiments).

They are package data so that they are found after a non-editable install too;
see :func:`egoflow.config.load_preset`.
"""
