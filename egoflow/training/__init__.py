"""Training: the LightningModule (the science), the run configuration, `fit` and its run folders."""
