"""Benchmarks run by glassloc-bench (one module per benchmark)."""
