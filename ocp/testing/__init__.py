"""Fixtures for tests and benchmarks, not part of the library's interface: QPs of the embedded
MPC's form with planted solutions and an independent oracle (:mod:`ocp.testing.qp_problems`), and
the condensed QPs the C solver takes, stored and loaded (:mod:`ocp.testing.condensed_qp`)."""
