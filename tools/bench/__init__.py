"""Benchmarks: ``make bench`` runs each as ``python -m tools.bench.NAME``."""
