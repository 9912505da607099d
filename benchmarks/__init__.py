"""The benchmark suites: `python -m benchmarks SUITE` (or `dfsph bench SUITE`); see benchmarks/README.md."""
