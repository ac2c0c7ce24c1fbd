"""The scene kinds of `prep synthetic --scenes`: name -> layout ``(rng, duration) -> Scene``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from egoflow.data_prep.synthetic.flying_objects import flying_objects_scene
from egoflow.data_prep.synthetic.layouts import Scene, street_scene

SCENE_LAYOUTS: dict[str, Callable[[np.random.Generator, float], Scene]] = {
    "street": street_scene,
    "flyingthings": flying_objects_scene,
}


def scene_layout(kind: str) -> Callable[[np.random.Generator, float], Scene]:
    if kind not in SCENE_LAYOUTS:
        raise ValueError(f"scenes must be one of {', '.join(SCENE_LAYOUTS)}, got {kind!r}")
    return SCENE_LAYOUTS[kind]
