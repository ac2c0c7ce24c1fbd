"""The `egoflow` command line: argument parsing only; the work is in egoflow.data_prep and egoflow."""
