"""Command-line entry points (`avloc ...`) and benchmarks."""
