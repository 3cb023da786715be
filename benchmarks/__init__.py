"""Benchmark scripts (see results/benchmarks/README.md)."""
