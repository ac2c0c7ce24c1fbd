"""Models shipped inside the package: ``pretrained:NAME`` wherever a checkpoint is asked for.

Each model is two files in this folder: ``NAME.ckpt`` (weights and the resolved run config, as
``egoflow fit`` writes them, without optimiser state) and ``NAME.json`` (what it was trained on, how,
and its measured metrics). Loading needs no network: the files travel with the package.
:mod:`.catalogue` resolves a name; :func:`egoflow.training.shipping.ship` makes the two files from a run.
"""
