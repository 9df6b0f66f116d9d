"""Benchmark: the QP warm start of the embedded MPC (``prio`` of ``ocp/mpc/c/dualqp.c``) on the
Panda controller's QP sequence.

The QPs are consecutive samples of the Panda closed loop of ``benchmarks.qp_solvers``
(:func:`benchmarks.qp_solvers.capture`: the Python controller, a 1 kg payload and -10 %
stiffness, nominal and with encoder noise), captured into
``benchmarks/results/warm_start_capture.npz`` on the first run (or with ``--capture``) and
rebuilt with ``mpc.qp_data``. Each QP is solved cold (from the unconstrained minimum) and warm: with the
sides active at the previous sample's warm solution, shifted by one stage
(:attr:`ocp.mpc.TrackingMPC.row_shift`, :func:`ocp.mpc.dualqp.preferred_sides`), as the
exported controller does. Both must give the same z (to 1e-9, relative) before anything is
recorded. No iteration cap (the controller's is ``qp_max_iter`` = 200: the counts above it
are reported). Times: median of ``--repeats`` solves per QP through ctypes.

``--chain``: the exported C controller of ``tests/test_mpc.py``'s 2-joint chain with a
1.2 rad/s motor-velocity limit (active rows at many samples), in the 1.2 s closed loop of
``test_closed_loop_c_with_mismatch_keeps_limits``' reference, compiled with and without
``MPCOptions.qp_warm_start``: iterations per step, and the largest torque difference.

``--planted``: the planted random QPs of ``tests/test_dualqp.py``, warm from their true
active set.

    nice python -m benchmarks.warm_start [--repeats 5] [--chain] [--planted]

writes ``benchmarks/results/warm_start.json`` and prints a table.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.warm_start")

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ocp.mpc.dualqp import DualQP, preferred_sides
from ocp.testing.condensed_qp import relative_difference

from .qp_solvers import TOL, capture, captured_steps, condensed_qp

RESULTS = Path(__file__).resolve().parent / "results" / "warm_start.json"
CAPTURE = RESULTS.with_name("warm_start_capture.npz")
CAP = 200  # the controller's qp_max_iter (the Panda's set-up, ocp.mpc.panda, keeps the default)


def _time(call, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        call()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def planted(seeds: int = 20) -> dict:
    """The planted QPs of the solver tests (:data:`ocp.testing.qp_problems.PLANTED` kinds,
    ``seeds`` seeds each), cold and warm from the true active set (the cold solution's signs): iterations."""
    from ocp.testing.qp_problems import PLANTED, random_qp

    out, worse = {}, []
    for name, kw in PLANTED.items():
        ic = iw = 0
        for seed in range(seeds):
            qp = random_qp(seed=seed, **kw)
            solver, val = DualQP.from_dense(qp.A, qp.slack)
            cold = solver.solve(qp.J0, qp.g, val, qp.lo, qp.hi)
            warm = solver.solve(qp.J0, qp.g, val, qp.lo, qp.hi, prio=np.sign(cold.lam).astype(np.intc))
            ic, iw = ic + cold.iterations, iw + warm.iterations
            if warm.iterations > cold.iterations:
                worse.append((name, seed, cold.iterations, warm.iterations))
        out[name] = (ic, iw)
    total = tuple(int(sum(v[k] for v in out.values())) for k in (0, 1))
    print("planted QPs, iterations cold / warm:", out, "total", total, "warm more on", worse)
    return dict(kinds=out, total=total, worse=worse)


def chain() -> dict:
    """The 2-joint closed loop, C controller warm and cold (module docstring)."""
    import tempfile

    import ocp
    import pga_casadi as pc
    from ocp.mpc import CompiledMPC, MPCOptions, TrackingMPC, closed_loop, rest_to_rest
    from pga_casadi.testing.chains import random_chain

    robot = pc.RobotModel.from_pinocchio(random_chain(2, 3))
    sea = ocp.SEAParameters(2, 500.0, 0.05, torque_limit=robot.effort_limit,
                            motor_velocity_limit=[1.2, 1.2], spring_torque_limit=robot.effort_limit)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.8, t_start=0.1)
    runs = {}
    for name, warm in (("cold", False), ("warm", True)):
        mpc = TrackingMPC(robot, sea, MPCOptions(horizon=8, qp_warm_start=warm))
        ctrl = CompiledMPC.build(mpc, tempfile.mkdtemp(prefix="ws_"), name=f"{name}_mpc")
        runs[name] = closed_loop(ctrl, ocp.ElasticJointPlant(robot, sea), ref, 1.2, mpc.dt)
    ic, iw = (np.asarray(runs[k].qp_iterations) for k in ("cold", "warm"))
    out = dict(steps=len(ic), steps_with_iterations=int(np.count_nonzero(ic)),
               iterations_total=(int(ic.sum()), int(iw.sum())), iterations_max=(int(ic.max()), int(iw.max())),
               steps_fewer=int(np.sum(iw < ic)), steps_more=int(np.sum(iw > ic)),
               max_du=float(np.abs(runs["cold"].step_u - runs["warm"].step_u).max()))
    print("2-joint chain, C controller, cold / warm:", json.dumps(out))
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--capture", action="store_true", help="run the closed loops again")
    parser.add_argument("--chain", action="store_true", help="only the 2-joint C closed loop")
    parser.add_argument("--planted", action="store_true", help="only the planted random QPs")
    args = parser.parse_args(argv)
    if args.planted:
        return planted()
    if args.chain:
        out = chain()
        RESULTS.with_name("warm_start_chain.json").write_text(json.dumps(
            {"command": "nice python -m benchmarks.warm_start --chain", "chain": out}, indent=1) + "\n")
        return out
    from ocp.mpc.panda import panda_tracking_mpc

    if args.capture or not CAPTURE.exists():
        capture(CAPTURE)
    mpc = panda_tracking_mpc()
    steps = captured_steps(CAPTURE)
    qps = [condensed_qp(mpc, s["xhat"], s["vbar"], s["qref"], s["d"]) for s in steps]
    solver = DualQP(qps[0].nz, qps[0].colind, qps[0].row, qps[0].slack)
    records, prev_lam, prev_regime = [], None, None
    for s, qp in zip(steps, qps):
        args_ = (qp.J0, qp.g, qp.val, qp.lo, qp.hi, 100000, TOL)
        prio = (preferred_sides(prev_lam, mpc.row_shift) if s["regime"] == prev_regime
                else None)  # the first sample of a closed loop starts cold
        cold = solver.solve(*args_)
        warm = solver.solve(*args_, prio=prio)
        if cold.status or warm.status:
            raise RuntimeError(f"t = {s['t']}: status {cold.status} cold, {warm.status} warm")
        diff = relative_difference(warm.z, cold.z)
        if diff > 1e-9:
            raise RuntimeError(f"t = {s['t']}: warm and cold differ by {diff:.1e}")
        records.append(dict(regime=s["regime"], t=s["t"], active=int(np.count_nonzero(cold.lam)),
                            cold_iterations=cold.iterations, warm_iterations=warm.iterations,
                            cold_s=_time(lambda a=args_: solver.solve(*a), args.repeats),
                            warm_s=_time(lambda a=args_, p=prio: solver.solve(*a, prio=p),
                                         args.repeats),
                            difference=diff))
        prev_lam, prev_regime = warm.lam, s["regime"]
    summary = {}
    for regime in dict.fromkeys(r["regime"] for r in records):
        rs = [r for r in records if r["regime"] == regime]
        ic = np.array([r["cold_iterations"] for r in rs])
        iw = np.array([r["warm_iterations"] for r in rs])
        tc = np.array([r["cold_s"] for r in rs])
        tw = np.array([r["warm_s"] for r in rs])
        summary[regime] = dict(
            qps=len(rs), iterations_median=(float(np.median(ic)), float(np.median(iw))),
            iterations_max=(int(ic.max()), int(iw.max())), iterations_total=(int(ic.sum()), int(iw.sum())),
            steps_fewer=int(np.sum(iw < ic)), steps_more=int(np.sum(iw > ic)),
            over_cap=(int(np.sum(ic > CAP)), int(np.sum(iw > CAP))),
            time_median_ms=(1e3 * float(np.median(tc)), 1e3 * float(np.median(tw))),
            time_max_ms=(1e3 * float(tc.max()), 1e3 * float(tw.max())),
            time_total_ms=(1e3 * float(tc.sum()), 1e3 * float(tw.sum())),
            max_difference=max(r["difference"] for r in rs))
    RESULTS.write_text(json.dumps({"command": "nice python -m benchmarks.warm_start",
                                   "summary": summary, "qps": records}, indent=1) + "\n")
    print("| regime | QPs | iterations median (cold / warm) | max | total | fewer / more steps "
          f"| > {CAP} | time median [ms] | max | total |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for regime, v in summary.items():
        f = "{0[0]:.0f} / {0[1]:.0f}".format
        ms = "{0[0]:.2f} / {0[1]:.2f}".format
        print(f"| {regime} | {v['qps']} | {f(v['iterations_median'])} | {f(v['iterations_max'])} "
              f"| {f(v['iterations_total'])} | {v['steps_fewer']} / {v['steps_more']} "
              f"| {f(v['over_cap'])} | {ms(v['time_median_ms'])} | {ms(v['time_max_ms'])} "
              f"| {ms(v['time_total_ms'])} |")
    return summary


if __name__ == "__main__":
    main()
