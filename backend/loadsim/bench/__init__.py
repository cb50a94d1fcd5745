"""The I/O boundary: one small interface to a bench, simulated or real."""
