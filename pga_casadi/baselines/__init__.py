"""Independent implementations to compare against, not part of the library's interface: Müller's
POE algorithm (:mod:`pga_casadi.baselines.poe`) and a plain RNEA with CasADi AD
(:mod:`pga_casadi.baselines.rnea`), the benchmarks' baselines and the tests' oracles."""
