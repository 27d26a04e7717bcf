"""Speed measurements; results go to benchmarks/results/<device-slug>.json."""
