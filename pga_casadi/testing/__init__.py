"""Fixtures for tests and benchmarks, not part of the library's interface: generated robots
(:func:`pga_casadi.testing.chains.random_chain`)."""
