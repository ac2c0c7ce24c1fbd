"""Benchmarks run by `egoflow bench NAME`. Each module exposes ``run(**options)``.

A ratio is printed only against a baseline measured in the same run. The reference implementation's
published figures (measured on another day) are printed beside ours with the machine-speed marker of
this run (:mod:`egoflow.bench.machine`), never divided by. Shared tools: one timer
(:mod:`egoflow.bench.timing`), one fresh-process runner (:func:`egoflow.bench.peak_memory.in_fresh_process`),
one row format (:mod:`egoflow.bench.rows`).
"""
