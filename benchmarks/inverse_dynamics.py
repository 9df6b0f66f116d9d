"""Benchmark: tau, tau', tau'' of the Panda by every method, and the scaling with n.

Run from the repository root (takes a few minutes; the Pinocchio harness is built once, ~2-5
minutes, and cached in benchmarks/build/):

    nice python -m benchmarks.inverse_dynamics            # Panda table + scaling plot
    nice python -m benchmarks.inverse_dynamics --quick    # fewer calls, n <= 12 (smoke run)

Per method, in one run: ``n_instructions`` of the CasADi Function after ``cse`` and ns per call
of its generated C compiled with ``cc -O3`` and timed in a C loop (median of 5 runs of >= 100 000
calls); Pinocchio's C++ API timed in a C++ loop the same way. Every compiled program's outputs
are checked against the PGA result before a time is kept. Writes
``benchmarks/results/inverse_dynamics.{json,md}`` and ``docs/figures/scaling.png``.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.inverse_dynamics")

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

import pga_casadi as pc
from pga_casadi.baselines.poe import poe_inverse_dynamics
from pga_casadi.baselines.rnea import ad_inverse_dynamics
from pga_casadi.codegen import compile_c
from pga_casadi.testing.chains import random_chain
from pga_casadi.trajectories import cosine_motion

from .ctiming import BUILD, build, compiler_version, instructions_per_call, round_robin

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
FIGURES = ROOT / "docs" / "figures"
ORDER = 2
VALGRIND = shutil.which("valgrind") is not None

# Pinocchio's C++ API: flags from the issue (the prebuilt library's Eigen alignment must match,
# so no -march=native).
PIN_FLAGS = [
    "-O3", "-std=c++17", "-DNDEBUG",
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
]
PIN_LIBS = ["-lpinocchio_parsers", "-lpinocchio_default", "-lurdfdom_model", "-lboost_filesystem",
            "-lboost_serialization", "-lconsole_bridge", "-ltinyxml2"]

def _prefix() -> Path:
    import cmeel

    return Path(cmeel.__file__).resolve().parent.parent / "cmeel.prefix"


def panda_urdf() -> Path:
    import example_robot_data.robots_loader as rl

    return Path(rl.getModelPath(rl.PandaLoader.path)) / rl.PandaLoader.path / "urdf" / "panda.urdf"


def pinocchio_binary() -> Path:
    """Build (once) the C++ harness against the pin wheel's headers and libraries."""
    src = Path(__file__).resolve().parent / "pinocchio_bench.cpp"
    exe = BUILD / "pinocchio_bench"
    if exe.exists() and exe.stat().st_mtime > src.stat().st_mtime:
        return exe
    BUILD.mkdir(parents=True, exist_ok=True)
    p = _prefix()
    inc = [f"-I{p / d}" for d in ("include", "include/eigen3", "include/urdfdom_headers",
                                   "include/urdfdom")]
    if not (p / "include" / "eigen3").exists():
        raise RuntimeError("Eigen headers missing: pip install 'pga-casadi[bench]' (cmeel-eigen)")
    print("building the Pinocchio harness (a few minutes) ...", flush=True)
    compile_c([src], exe, flags=(*PIN_FLAGS, *inc), compiler=os.environ.get("CXX", "c++"),
              libraries=(f"-L{p / 'lib'}", f"-Wl,-rpath,{p / 'lib'}", *PIN_LIBS))
    return exe


def run_pinocchio(x: list, calls: int, repeats: int) -> dict:
    exe = pinocchio_binary()
    stdin = " ".join(repr(float(v)) for v in np.concatenate(x[:5]))
    out = subprocess.run([str(exe), str(panda_urdf()), str(calls), str(repeats)], input=stdin,
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{exe.name} failed ({out.returncode}): {out.stderr}")
    return json.loads(out.stdout)


def machine() -> dict:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import pinocchio

    return {"cpu": cpu, "cores": os.cpu_count(), "system": platform.platform(),
            "compiler": compiler_version(), "cflags": "-O3", "casadi": ca.__version__,
            "pinocchio": pinocchio.__version__, "python": platform.python_version(),
            "load_average_1_5_15_min": os.getloadavg()}


def _median(values) -> float:
    return float(np.median(values))


def panda_results(calls: int, repeats: int) -> list:
    robot = pc.RobotModel.from_example_robot_data("panda")
    x = cosine_motion(1.0, ORDER + 3)  # the paper's test motion (docs/reference/paper-test-data.md)
    funcs = {
        "pga": pc.inverse_dynamics(robot, ORDER),
        "pga_paper": pc.inverse_dynamics(robot, ORDER, formulation="paper"),
        "poe": poe_inverse_dynamics(robot.pinocchio_model, ORDER),
        "ad_rnea": ad_inverse_dynamics(robot.pinocchio_model, ORDER),
    }
    reference = [np.array(v).ravel() for v in funcs["pga"](*x)]
    for name, f in funcs.items():  # every method computes the same numbers
        for got, want in zip([np.array(v).ravel() for v in f(*x)], reference, strict=True):
            if np.max(np.abs(got - want)) > 1e-8 * max(1.0, np.max(np.abs(want))):
                raise RuntimeError(f"{name} disagrees with pga at the benchmark state")
    pin_out = run_pinocchio(x, 1, 1)
    for key, k in (("tau", 0), ("dtau", 1), ("ddtau", 2)):
        err = np.max(np.abs(np.array(pin_out[key]) - reference[k]))
        if err > 1e-8 * max(1.0, np.max(np.abs(reference[k]))):
            raise RuntimeError(f"Pinocchio's {key} disagrees with pga by {err:.3g}")
    programs = {name: build(name, f, x, "panda") for name, f in funcs.items()}
    runners = {name: (lambda p=p: p.run(calls, 1)["ns_per_call"][0])
               for name, p in programs.items()}
    runners["pinocchio"] = lambda: {k: v[0] for k, v in
                                    run_pinocchio(x, calls, 1)["ns_per_call"].items()}
    times = round_robin(runners, repeats)
    # executed machine instructions per call: deterministic, unlike time on a shared machine
    ir = {name: p.instructions_per_call() for name, p in programs.items()} if VALGRIND else {}
    if VALGRIND:
        stdin = " ".join(repr(float(v)) for v in np.concatenate(x[:5]))
        for name, arg in (("pinocchio_rnea", "rnea"), ("pinocchio_derivatives", "derivatives"),
                          ("pinocchio_second_order", "second_order")):
            ir[name] = instructions_per_call(
                lambda c, a=arg: [str(pinocchio_binary()), str(panda_urdf()), str(c), "1", a],
                200, stdin=stdin)
    rows = []
    outputs = {"pga": "tau, dtau, ddtau", "pga_paper": "tau, dtau, ddtau",
               "poe": "tau, dtau, ddtau", "ad_rnea": "tau, dtau, ddtau"}
    for name, f in funcs.items():
        rows.append({"method": name, "outputs": outputs[name], "n_instructions": f.n_instructions(),
                     "ns_per_call": _median(times[name]), "ns_min": min(times[name]),
                     "ns_runs": times[name], "x86_instructions_per_call": ir.get(name)})
    for name, outs in (("pinocchio_rnea", "tau"), ("pinocchio_derivatives", "tau, dtau"),
                       ("pinocchio_second_order", "tau, dtau, ddtau")):
        t = times[name]
        rows.append({"method": name, "outputs": outs, "n_instructions": None,
                     "ns_per_call": _median(t), "ns_min": min(t), "ns_runs": t,
                     "x86_instructions_per_call": ir.get(name)})
    return rows


SCALING_N = (2, 4, 7, 10, 15, 20, 30, 40, 50, 60)
SCALING_METHODS = ("pga", "poe", "ad_rnea")


def scaling_results(sizes, repeats: int, budget_ns: float) -> list:
    rows = []
    for n in sizes:
        model = random_chain(n, seed=n, prismatic_every=0)
        robot = pc.RobotModel.from_pinocchio(model)
        funcs = {
            "pga": pc.inverse_dynamics(robot, ORDER),
            "poe": poe_inverse_dynamics(model, ORDER),
            "ad_rnea": ad_inverse_dynamics(model, ORDER),
        }
        x = [np.random.default_rng(n).uniform(-1, 1, n) for _ in range(ORDER + 3)]
        # about budget_ns per repeat, from ~1 ns per instruction
        calls = {k: int(max(200, min(100_000, budget_ns / f.n_instructions())))
                 for k, f in funcs.items()}
        programs = {k: build(k, f, x, f"chain{n}") for k, f in funcs.items()}
        times = round_robin({k: (lambda p=p, c=calls[k]: p.run(c, 1)["ns_per_call"][0])
                             for k, p in programs.items()}, repeats)
        for name, f in funcs.items():
            ir = programs[name].instructions_per_call(200) if VALGRIND else None
            rows.append({"n": n, "method": name, "n_instructions": f.n_instructions(),
                         "ns_per_call": _median(times[name]), "ns_min": min(times[name]),
                         "calls": calls[name], "x86_instructions_per_call": ir})
        print(f"  n = {n:2d}: " + ", ".join(
            f"{r['method']} {r['n_instructions']} instr {r['ns_per_call']:.0f} ns"
            for r in rows[-len(funcs):]), flush=True)
    return rows


def targets(rows: list) -> dict:
    by = {r["method"]: r for r in rows}
    pga = by["pga"]
    return {
        "pga_over_poe_instructions": pga["n_instructions"] / by["poe"]["n_instructions"],
        "pga_over_ad_rnea_instructions": pga["n_instructions"] / by["ad_rnea"]["n_instructions"],
        "pga_over_pinocchio_rnea_time": pga["ns_per_call"] / by["pinocchio_rnea"]["ns_per_call"],
        "pga_over_pinocchio_rnea_x86_instructions": (
            pga["x86_instructions_per_call"] / by["pinocchio_rnea"]["x86_instructions_per_call"]
            if pga.get("x86_instructions_per_call") else float("nan")),
        "limits": {"pga_over_poe_instructions": 0.85, "pga_over_ad_rnea_instructions": 0.7,
                   "pga_over_pinocchio_rnea_time": 1.0},
    }


def markdown(result: dict) -> str:
    rows = result["results"]
    pga = next(r for r in rows if r["method"] == "pga")
    out = [f"Panda (n = 7), order {result['order']}: tau, tau', tau'' at the paper's test "
           f"motion, t = 1 s. Machine: {result['machine']['cpu']}, "
           f"{result['machine']['compiler']}, CasADi {result['machine']['casadi']}, "
           f"Pinocchio {result['machine']['pinocchio']}.", "",
           "| method | computes | n_instructions | x pga | ns per call (median) | x pga "
           "| x86 instructions per call | x pga |",
           "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        ni = r["n_instructions"]
        ni_s, ni_r = ("-", "-") if ni is None else (f"{ni}", f"{ni / pga['n_instructions']:.2f}")
        ir, ir0 = r.get("x86_instructions_per_call"), pga.get("x86_instructions_per_call")
        ir_s, ir_r = ("-", "-") if ir is None else (f"{ir:.0f}", f"{ir / ir0:.2f}")
        out.append(f"| {r['method']} | {r['outputs']} | {ni_s} | {ni_r} | "
                   f"{r['ns_per_call']:.0f} | {r['ns_per_call'] / pga['ns_per_call']:.2f} | "
                   f"{ir_s} | {ir_r} |")
    t = result["targets"]
    out += ["", "Targets (measured in this run):", "",
            f"- pga / poe instructions = {t['pga_over_poe_instructions']:.3f} (target <= 0.85)",
            f"- pga / ad_rnea instructions = {t['pga_over_ad_rnea_instructions']:.3f} "
            "(target <= 0.7)",
            f"- pga (tau, tau', tau'') / pinocchio_rnea (tau) time = "
            f"{t['pga_over_pinocchio_rnea_time']:.3f} (target < 1); executed instructions: "
            f"{t['pga_over_pinocchio_rnea_x86_instructions']:.3f}"]
    if result.get("scaling"):
        sizes = sorted({r["n"] for r in result["scaling"]})
        out += ["", "Scaling, random revolute chains (`random_chain(n, seed=n, prismatic_every=0)`)"
                ", order 2: CasADi instructions / ns per call (median) / x86 instructions per "
                "call", "",
                "| n | " + " | ".join(SCALING_METHODS) + " |",
                "|---:|" + "---:|" * len(SCALING_METHODS)]
        for n in sizes:
            cells = []
            for m in SCALING_METHODS:
                r = next(r for r in result["scaling"] if r["n"] == n and r["method"] == m)
                ir = r.get("x86_instructions_per_call")
                cells.append(f"{r['n_instructions']} / {r['ns_per_call']:.0f} / "
                             + ("-" if ir is None else f"{ir:.0f}"))
            out.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def plot_scaling(scaling: list, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    have_ir = all(r.get("x86_instructions_per_call") for r in scaling)
    fig, axes = plt.subplots(1, 3 if have_ir else 2, figsize=(14 if have_ir else 10, 4))
    for m in SCALING_METHODS:
        rs = sorted((r for r in scaling if r["method"] == m), key=lambda r: r["n"])
        ns = [r["n"] for r in rs]
        axes[0].plot(ns, [r["n_instructions"] for r in rs], "o-", label=m)
        separate = any(r.get("note") for r in rs)  # re-measured apart from the others
        axes[1].plot(ns, [r["ns_per_call"] / 1000 for r in rs], "o-",
                     label=m + (" (separate run)" if separate else ""))
        if have_ir:
            axes[2].plot(ns, [r["x86_instructions_per_call"] for r in rs], "o-", label=m)
    axes[0].set_ylabel("CasADi instructions after cse")
    axes[1].set_ylabel("time per call of -O3 C (us, median)")
    if have_ir:
        axes[2].set_ylabel("x86 instructions executed per call")
    for ax in axes:
        ax.set_xlabel("number of joints n")
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle("tau, tau', tau'' of random revolute chains")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer calls and n <= 12")
    parser.add_argument("--calls", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-scaling", action="store_true")
    parser.add_argument("--max-n", type=int, default=max(SCALING_N),
                        help="largest chain of the scaling series (gcc needs minutes for n > 30)")
    args = parser.parse_args(argv)
    calls = 20_000 if args.quick else args.calls
    started = time.time()
    print("Panda ...", flush=True)
    rows = panda_results(calls, args.repeats)
    result = {"robot": "panda", "order": ORDER, "machine": machine(), "results": rows,
              "targets": targets(rows), "scaling": []}
    if not args.no_scaling:
        print("scaling ...", flush=True)
        sizes = [n for n in SCALING_N if n <= (12 if args.quick else args.max_n)]
        result["scaling"] = scaling_results(sizes, args.repeats, 5e7 if args.quick else 2e8)
        plot_scaling(result["scaling"], FIGURES / "scaling.png")
    result["seconds"] = round(time.time() - started, 1)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "inverse_dynamics.json").write_text(json.dumps(result, indent=1) + "\n")
    table = markdown(result)
    (RESULTS / "inverse_dynamics.md").write_text(table)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
