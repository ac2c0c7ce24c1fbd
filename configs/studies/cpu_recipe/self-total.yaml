# Table 4 at the CPU recipe (docs/evidence/cpu_recipe.md): mode "self", total flow (HPLFlowNet alone); otherwise
# self-k5.yaml.
extends: studies/cpu_recipe/base
train:
  mode: self
  lr_decay: {start_epoch: 20, every_epochs: 6, factor: 0.5}
  max_steps: 3600
  val_every_epochs: 4
model: {variant: total}
