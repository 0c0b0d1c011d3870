"""The simulation: the multi-rate loop, the compiled step, schedule, radio, sensing."""
