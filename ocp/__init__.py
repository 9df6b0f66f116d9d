"""Trajectory optimisation of robots with series elastic actuators, on the flat outputs q."""

from .sea import SEAParameters, flat_map_expressions, flat_maps

__all__ = ["SEAParameters", "flat_maps", "flat_map_expressions"]
