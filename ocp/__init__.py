"""Trajectory optimisation of robots with series elastic actuators, on the flat outputs q."""

from .plant import ElasticJointPlant, with_payload
from .sea import SEAParameters, flat_map_expressions, flat_maps

__all__ = ["SEAParameters", "flat_maps", "flat_map_expressions", "ElasticJointPlant", "with_payload"]
