"""Benchmarks (``make bench``): speed and memory goals, written to ``bench/results.json``."""
