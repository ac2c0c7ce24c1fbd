"""Packages: those discovered, plus the repository's top-level configs/ folder installed as egoflow/configs.

The presets are package data that egoflow_base.presets.configs_root finds in the installed egoflow package, so the wheel
installs no top-level ``configs`` package. configs/studies/ (the studies' configs, run from a source checkout) is left
out. pyproject.toml holds everything else.
"""

from pathlib import Path

from setuptools import find_packages, setup

STUDIES = "studies"
CONFIG_KINDS = sorted(p.name for p in Path(__file__).parent.joinpath("configs").iterdir() if p.is_dir() and p.name != STUDIES)

setup(
    packages=find_packages(include=["egoflow_base*", "egoflow*", "cli*", "data_prep*"])
    + ["egoflow.configs", *(f"egoflow.configs.{kind}" for kind in CONFIG_KINDS)],
    package_dir={"egoflow.configs": "configs"},
)
