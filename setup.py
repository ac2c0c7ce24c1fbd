"""Packages: egoflow (egoflow.base included), the repository's top-level cli/, data_prep/ and configs/ folders installed
as egoflow.cli, egoflow.data_prep and egoflow/configs.

The wheel installs one top-level package, egoflow, so no other distribution's ``cli`` or ``data_prep`` collides with
ours. The presets are package data that egoflow.base.presets.configs_root finds beside egoflow.base. configs/studies/
(the studies' configs, run from a source checkout) is left out. pyproject.toml holds everything else.
"""

from pathlib import Path

from setuptools import find_packages, setup

HERE = Path(__file__).parent
STUDIES = "studies"
CONFIG_KINDS = sorted(p.name for p in HERE.joinpath("configs").iterdir() if p.is_dir() and p.name != STUDIES)
MAPPED = {"egoflow.cli": "cli", "egoflow.data_prep": "data_prep"}  # installed name -> repository folder


def _mapped(name: str, folder: str) -> list[str]:
    return [name, *(f"{name}.{sub}" for sub in find_packages(folder))]


setup(
    packages=find_packages(include=["egoflow", "egoflow.*"])
    + [package for name, folder in MAPPED.items() for package in _mapped(name, folder)]
    + ["egoflow.configs", *(f"egoflow.configs.{kind}" for kind in CONFIG_KINDS)],
    package_dir={**MAPPED, "egoflow.configs": "configs"},
)
