"""Bridges to simulators this project did not write (highway-env; later the Udacity simulator)."""
