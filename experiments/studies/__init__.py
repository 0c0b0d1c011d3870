"""Studies built on runs: run folders, compare, reproduce, sweep, tuning."""
