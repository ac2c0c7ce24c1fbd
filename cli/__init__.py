"""The `egoflow` command line: argument parsing only; the work is in data_prep and egoflow."""
