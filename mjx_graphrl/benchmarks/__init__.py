"""Throughput benchmarks: `python -m mjx_graphrl.benchmarks <name> [options]` (see `--help`)."""
