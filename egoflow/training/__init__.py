"""Training and evaluation: the LightningModule (the science) and its run-folder plumbing."""
