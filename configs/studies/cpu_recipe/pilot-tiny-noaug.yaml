# A CPU-recipe pilot (docs/evidence/cpu_recipe.md): pilot-tiny without augmentation (a deliberate difference: the
# published protocol augments), to see whether augmentation is what keeps the ego-motion from being learned.
extends: studies/cpu_recipe/pilot-tiny
data: {augment: null}
