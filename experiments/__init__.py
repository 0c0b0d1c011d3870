"""Wiring, I/O and the command line of wmrlab."""
