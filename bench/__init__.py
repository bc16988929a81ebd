"""Benchmarks of vcs-edge (run as ``python -m bench.NAME``)."""
