"""Benchmark of the exported embedded MPC on the elastic Panda: robustness map and call times.

1. Export the Panda controller (ocp.mpc.panda.panda_tracking_mpc) as C and compile it (-O2), for
   the known input delays of the map (1, 2, 3 inner periods of 1 ms).
2. Robustness map: the compiled controller (ctypes) in the independent closed loop of
   benchmarks/mpc_loop.py (own RK4 plant at 25 us, Pinocchio ABA, every limit checked at every
   RK4 step) on the minimum-time plan, condition by condition, over several noise seeds:
   holds (no fallback status, no limit exceeded, every torque finite), worst limit use,
   tracking RMS / max, fallback steps.
3. Call times: the recorded calls of the first seed of the envelope condition (link noise
   1e-4 rad) replayed in a C loop (benchmarks/mpc_replay.c, clock_gettime around every call,
   per-call minimum over runs), without a clock (every QP to its end; the replay must give the
   closed loop's torques) and with the clock of the step time budget; p50 / p99 / worst step
   against the 1 ms inner period, and the instruction counts of every step under callgrind
   (load-independent).
4. The Python controller on the same inputs: its torques against the C torques.

Writes benchmarks/results/mpc.json and mpc.md.

    nice python -m benchmarks.mpc [--seeds 3] [--runs 5] [--reuse-build] [--quick | --timing-only
        | --only TEXT ...]
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.mpc")

import argparse
import glob
import json
import multiprocessing
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np  # noqa: E402

from ocp import panda  # noqa: E402
from ocp.mpc import CompiledMPC, MPCController, compile_mpc, export_mpc  # noqa: E402
from ocp.mpc.dualqp import CFLAGS  # noqa: E402
from ocp.mpc.panda import minimum_time_reference, panda_tracking_mpc  # noqa: E402

from .mpc_loop import Condition, panda_limits, run  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NAME = "panda_mpc"
T_REST, T_PAD = 0.1, 0.3
#: unmodelled friction of the plant: motor Coulomb [Nm], motor viscous and link viscous
#: [Nm s/rad], per joint (larger on the big drives 1-4)
FRICTION = dict(motor_coulomb=[0.5] * 4 + [0.2] * 3, motor_viscous=[0.5] * 4 + [0.1] * 3,
                link_damping=[0.2] * 4 + [0.05] * 3)


def conditions() -> list[Condition]:
    """The map. Base: link noise 1e-5 rad, motor noise 1e-6 rad, 21-bit encoders, a known
    1 ms delay, the plant the model's; each row changes what its name says."""
    C = Condition
    rows = [C(f"link noise {v:.0e} rad", link_noise=v) for v in (1e-5, 3e-5, 1e-4, 3e-4)]
    rows += [C(f"{b}-bit link encoder, no other noise", link_noise=0.0, motor_noise=0.0,
               link_bits=b, motor_bits=21) for b in (21, 19, 17)]
    rows += [C(f"known delay {d} ms", known_delay=d) for d in (2, 3)]
    rows += [C(f"unknown delay {d} ms", unknown_delay=d) for d in (1, 3)]
    rows += [C(f"stiffness {100 * k:+.0f} %", stiffness_error=k) for k in (-0.2, 0.2)]
    rows += [C(f"payload {m:g} kg unknown", payload=m) for m in (1.0, 2.0)]
    rows += [C("friction", **FRICTION)]
    rows += [C("envelope: link 1e-4 rad, 19-bit link, 21-bit motor, known 1 ms",
               link_noise=1e-4, link_bits=19),
             C("link 5e-5 rad, friction, stiffness -20 %, 2 kg unknown", link_noise=5e-5,
               link_bits=19, stiffness_error=-0.2, payload=2.0, **FRICTION),
             C("combination: link 1e-4 rad 19-bit, unknown 1 ms, stiffness -20 %, 2 kg, friction",
               link_noise=1e-4, link_bits=19, unknown_delay=1, stiffness_error=-0.2,
               payload=2.0, **FRICTION)]
    return rows


ENVELOPE = "envelope: link 1e-4 rad, 19-bit link, 21-bit motor, known 1 ms"
CHECK_MODEL = "link 5e-5 rad, friction, stiffness -20 %, 2 kg unknown"
#: the runs (first seed) whose calls are replayed in C for the call times
REPLAYED = (ENVELOPE, CHECK_MODEL)


#: the flags of a build for this machine's CPU (``--native``): its SIMD width and fused
#: multiply-adds (GCC contracts a * b + c only when told, ISO C mode)
NATIVE_FLAGS = ("-march=native", "-ffp-contract=fast")


def build(build_dir: Path, delays, reuse: bool, pool: ThreadPoolExecutor, flags=()) -> dict:
    """{delay: future of (library path, seconds)}: exported and compiled in parallel."""
    def one(d):
        out = build_dir / f"delay{d}"
        lib = out / f"{NAME}.so"
        t0 = time.perf_counter()
        if not (reuse and lib.exists()):
            lib = compile_mpc(export_mpc(panda_tracking_mpc(input_delay=d), out, NAME).source,
                              extra_flags=flags)
        return lib, time.perf_counter() - t0

    return {d: pool.submit(one, d) for d in delays}


_WORKER = {}


def _worker_run(lib: str, cond: Condition, seed: int, record: bool) -> dict:
    """One closed loop in a worker process (spawned: it loads the library and the model)."""
    if "ref" not in _WORKER:
        _WORKER["ref"] = minimum_time_reference(t_start=T_REST)
        _WORKER["robot"], _WORKER["sea"] = panda.panda_robot(), panda.stiff_sea()
    if lib not in _WORKER:
        _WORKER[lib] = CompiledMPC(lib, NAME)
    ctrl, ref, robot, sea = _WORKER[lib], _WORKER["ref"], _WORKER["robot"], _WORKER["sea"]
    ctrl.reset()
    return run(ctrl, robot.pinocchio_model, sea, panda_limits(sea, robot), ref,
               ref.t[-1] + T_PAD, ctrl.dt, cond, seed, record)


def replay_binary(build_dir: Path, callgrind: bool = False, flags=()) -> Path:
    lib_dir = build_dir / "delay1"
    exe = lib_dir / ("mpc_replay_cg" if callgrind else "mpc_replay")
    cmd = ["cc", *CFLAGS, *flags, f"-DMPC_HEADER=\"{NAME}.h\"", f"-DPREFIX={NAME}",
           f"-DUPREFIX={NAME.upper()}", *(["-DMPC_CALLGRIND"] if callgrind else []),
           f"-I{lib_dir}", str(ROOT / "benchmarks" / "mpc_replay.c"), str(lib_dir / f"{NAME}.so"),
           f"-Wl,-rpath,{lib_dir}", "-o", str(exe), "-lm"]  # the same -O2 build as in the loop
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the replay loop failed: {' '.join(cmd)}\n{proc.stderr}")
    return exe


def replay(exe: Path, calls: np.ndarray, runs: int, clock: bool, n: int) -> dict:
    """Per-call times [us] (minimum over runs), iterations, statuses, flags and torques."""
    inp, outp = exe.parent / "replay_in.bin", exe.parent / "replay_out.bin"
    calls.astype(np.float64).tofile(inp)
    proc = subprocess.run([str(exe), str(inp), str(outp), str(len(calls)), str(runs),
                           str(int(clock))], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"replay failed ({proc.returncode}): {proc.stderr}")
    raw = np.fromfile(outp, dtype=np.float64).reshape(runs, len(calls), 4 + n)
    return {"us": raw[:, :, 0].min(axis=0) * 1e6, "us_all": raw[:, :, 0] * 1e6,
            "iterations": raw[0, :, 1], "status": raw[:, :, 2], "flag": raw[:, :, 3],
            "u": raw[0, :, 4:]}


def callgrind_steps(exe: Path, calls: np.ndarray) -> np.ndarray | None:
    """Instructions of every step under callgrind (one dump per step), None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    inp, outp = exe.parent / "replay_in_cg.bin", exe.parent / "replay_out_cg.bin"
    calls.astype(np.float64).tofile(inp)
    prefix = exe.parent / "callgrind.out"
    for f in glob.glob(f"{prefix}*"):
        os.remove(f)
    proc = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={prefix}",
                           str(exe), str(inp), str(outp), str(len(calls)), "1", "0"],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"callgrind failed: {proc.stderr[-2000:]}")
    counts = {}
    for f in glob.glob(f"{prefix}.*"):
        m = re.search(r"\.(\d+)$", f)
        text = Path(f).read_text()
        tot = re.search(r"^(?:summary|totals):\s*(\d+)", text, flags=re.M)
        if m and tot and "Client Request" in text:  # a dump after a step, not the one at exit
            counts[int(m.group(1))] = int(tot.group(1))
    n_steps = int(np.sum(calls[:, 0] != 0))
    values = [counts[k] for k in sorted(counts)][:n_steps]
    return np.array(values, dtype=float) if len(values) == n_steps else None


def summarise(cond: Condition, runs: list) -> dict:
    use = [r["worst_limit_use"] for r in runs]
    worst = runs[int(np.argmax(use))]
    holds = all(r["fallback_steps"] == 0 and r["worst_limit_use"] <= 1.0 + 1e-9
                and r["all_torques_finite"] for r in runs)
    rms = [r["tracking_rms_mrad"] for r in runs]
    return {"condition": cond.name, "holds": holds, "seeds": len(runs),
            "worst_limit_use": max(use), "worst_limit": worst["worst_limit"],
            "tracking_rms_mrad": [min(rms), max(rms)],
            "tracking_max_mrad": max(r["tracking_max_mrad"] for r in runs),
            "fallback_steps": sum(r["fallback_steps"] for r in runs),
            "beyond_envelope_steps": sum(r.get("beyond_envelope_steps", 0) for r in runs),
            "monitor_max": np.max([r["monitor_max"] for r in runs], axis=0).tolist()
            if runs[0].get("monitor_max") else None,
            "monitor_p50": np.median([r["monitor_p50"] for r in runs], axis=0).tolist()
            if runs[0].get("monitor_p50") else None,
            "longest_fallback_run": max(r["longest_fallback_run"] for r in runs),
            "qp_iterations_max": max(r["qp_iterations_max"] for r in runs),
            "kappa_final": worst.get("kappa_final"),
            "runs": [{k: v for k, v in r.items() if k != "monitor"} for r in runs]}  # no traces


def markdown(table: list, timing: dict) -> str:
    lines = ["| condition | holds | worst limit use | tracking RMS / max [mrad] | fallback steps |"
             " beyond-envelope steps | max QP iterations |", "|---|---|---|---|---|---|---|"]
    for r in table:
        lo, hi = r["tracking_rms_mrad"]
        lines.append(f"| {r['condition']} | {'yes' if r['holds'] else '**no**'} | "
                     f"{r['worst_limit_use']:.3f} ({r['worst_limit']}) | {lo:.2f}-{hi:.2f} / "
                     f"{r['tracking_max_mrad']:.1f} | {r['fallback_steps']} | "
                     f"{r['beyond_envelope_steps']} | "
                     f"{r['qp_iterations_max']} |")
    return "\n".join(lines) + "\n\n```json\n" + json.dumps(timing, indent=2) + "\n```\n"


def call_times(exe: Path, exe_cg: Path, mpc1, recorded: dict, runs: int) -> dict:
    """Step and inner-call times of a recorded run replayed in C (without and with the clock
    of the step time budget), its QP iterations, callgrind's instructions per step and the
    Python twin's torques on the same inputs against the C ones."""
    n = mpc1.n
    calls = recorded["calls"]
    is_step = calls[:, 0] != 0
    free = replay(exe, calls, runs, clock=False, n=n)
    du = float(np.max(np.abs(free["u"] - recorded["u"])))
    if du > 1e-12:
        raise RuntimeError(f"the C replay did not reproduce the closed loop's torques: {du:.3e} Nm")
    timed = replay(exe, calls, runs, clock=True, n=n)
    ir = callgrind_steps(exe_cg, calls)
    py = MPCController(mpc1)
    u_py = []
    for c in calls:
        y, window = c[2:2 + 2 * n], c[2 + 2 * n:].reshape(mpc1.horizon + 1, n)
        u_py.append(py.step(y, window)[0] if c[0] else py.torque(y, c[1]))
    step_free, step_timed = free["us"][is_step], timed["us_all"][:, is_step]
    it = free["iterations"][is_step]
    active = it > 0

    def pct(v, p):
        return float(np.percentile(v, p))
    return {
        "steps": int(is_step.sum()),
        "no_clock_step_us_p50_p99_max": [pct(step_free, 50), pct(step_free, 99),
                                         float(step_free.max())],
        "no_clock_active_step_us_p50_max": [pct(step_free[active], 50),
                                            float(step_free[active].max())] if active.any()
        else None,
        "no_clock_inner_call_us_p50_max": [pct(free["us"][~is_step], 50),
                                           float(free["us"][~is_step].max())],
        "qp_iterations_p50_max": [pct(it, 50), int(it.max())],
        "steps_with_active_rows": int(active.sum()),
        "clock_step_us_p99_max_every_run": [[pct(s, 99), float(s.max())] for s in step_timed],
        "clock_budget_stops_every_run": [int(np.sum(f[is_step] == 4)) for f in timed["flag"]],
        "callgrind_step_instructions_p50_p99_max": None if ir is None
        else [pct(ir, 50), pct(ir, 99), float(ir.max())],
        "callgrind_active_step_instructions_max": None if ir is None or not active.any()
        else float(ir[active].max()),
        "c_vs_python_max_du_nm": float(np.max(np.abs(np.array(u_py) - recorded["u"]))),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="noise seeds per condition")
    ap.add_argument("--runs", type=int, default=5, help="replay runs for the timing")
    ap.add_argument("--build", type=str, default=str(ROOT / "build" / "mpc_bench"))
    ap.add_argument("--reuse-build", action="store_true",
                    help="load the libraries of an earlier run instead of exporting again")
    ap.add_argument("--quick", action="store_true",
                    help="the envelope condition only, one seed (a smoke run)")
    ap.add_argument("--timing-only", action="store_true",
                    help="the envelope condition's first seed and the replay")
    ap.add_argument("--native", action="store_true",
                    help="compile for this machine's CPU (-march=native -ffp-contract=fast)")
    ap.add_argument("--only", type=str, nargs="+", default=None, metavar="TEXT",
                    help="the conditions whose names contain one of these texts (and the "
                         "envelope's, for the replay); results go to mpc_subset.{json,md}")
    args = ap.parse_args()
    build_dir = Path(args.build)
    rows = conditions()
    if args.quick or args.timing_only:
        rows = [c for c in rows if c.name == ENVELOPE]
    elif args.only:
        rows = [c for c in rows if c.name in REPLAYED or any(s in c.name for s in args.only)]
    seeds = 1 if args.quick or args.timing_only else args.seeds
    delays = sorted({c.known_delay for c in rows})
    t_start = time.perf_counter()
    threads = ThreadPoolExecutor(max_workers=3)
    flags = NATIVE_FLAGS if args.native else ()
    libs = build(build_dir, delays, args.reuse_build, threads, flags)
    minimum_time_reference()  # solved here once if missing
    mpc1 = panda_tracking_mpc(input_delay=1)
    # the map in two worker processes, each condition as soon as its library is built
    procs = ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn"))
    jobs, pending = {}, list(rows)
    while pending:
        for cond in [c for c in pending if libs[c.known_delay].done()]:
            lib = str(libs[cond.known_delay].result()[0])
            for seed in range(1, seeds + 1):
                jobs[(cond.name, seed)] = procs.submit(_worker_run, lib, cond, seed,
                                                       cond.name in REPLAYED and seed == 1)
            pending.remove(cond)
        time.sleep(1.0)
    table, recorded = [], {}
    for cond in rows:
        runs = [jobs[(cond.name, seed)].result() for seed in range(1, seeds + 1)]
        if cond.name in REPLAYED:
            recorded[cond.name] = {"calls": runs[0].pop("calls"), "u": runs[0].pop("u")}
        row = summarise(cond, runs)
        table.append(row)
        print(json.dumps({k: v for k, v in row.items() if k != "runs"}), flush=True)
    procs.shutdown()
    threads.shutdown()
    map_minutes = (time.perf_counter() - t_start) / 60
    ctrls = {d: (None, CompiledMPC(f.result()[0], NAME), f.result()[1]) for d, f in libs.items()}
    exe = replay_binary(build_dir, flags=flags)
    exe_cg = replay_binary(build_dir, callgrind=True, flags=flags)
    replays = {name: call_times(exe, exe_cg, mpc1, rec, args.runs) | {"replayed": name + ", seed 1"}
               for name, rec in recorded.items()}
    timing = replays[ENVELOPE] | {
        "other_replays": {k: v for k, v in replays.items() if k != ENVELOPE},
        "inner_period_us": 1e6 * mpc1.inner_period,
        "step_budget_us": None if mpc1.options.step_budget_seconds is None
        else 1e6 * mpc1.options.step_budget_seconds,
        "controller_memory_bytes": ctrls[1][1].memory_bytes,
        "extra_compile_flags": list(flags),
        "export_and_compile_seconds": {d: round(v[2], 1) for d, v in ctrls.items()},
        "map_and_builds_minutes": round(map_minutes, 1),
        "uptime": subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip(),
        "machine": platform.processor() or platform.machine(),
        "command": "python -m benchmarks.mpc " + " ".join(sys.argv[1:]),
    }
    result = {"robot": "panda", "horizon": mpc1.horizon, "dt": mpc1.dt,
              "plan": "minimum time (ocp.mpc.panda.minimum_time_reference), "
                      f"{T_REST} s rest before, {T_PAD} s after",
              "friction": FRICTION, "table": table, "timing": timing}
    name = ("mpc_quick" + ("_native" if args.native else "") if args.quick or args.timing_only
            else "mpc_subset" if args.only else "mpc")
    out = ROOT / "benchmarks" / "results"
    (out / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
    (out / f"{name}.md").write_text(markdown(table, timing))
    print(json.dumps(timing, indent=2))


if __name__ == "__main__":
    main()
