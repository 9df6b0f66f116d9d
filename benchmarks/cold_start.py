"""The main example's first run and rerun as a process, and the levers of its run time.

    python -m benchmarks.cold_start [--repeat 1] [--no-process] [--no-compile] [--no-simulation]

1. **Process** (``--process``): ``examples/panda_min_time.py`` in a fresh clone of this
   repository's HEAD (``git clone``), with an empty compiled-derivative cache
   (``$PGA_CASADI_CACHE`` in a new directory: the -O0 build, then the full build (-Og) in
   the background, :mod:`ocp.compiled`), rerun at once, and rerun once that library is in place:
   process wall time (import to plots), the CPU seconds of the process and the compilers it
   waits for (user + system, ``getrusage`` of the children), the solve's own time and
   iterations (the example's check.json), the load average before and after, and the build
   lines the example printed. On a machine with c cores the wall time cannot fall below
   CPU / c.
2. **Compile** (``--compile``): the example's point derivatives (elastic plan) compiled one C
   file each, as ``ocp.compiled`` does, with CasADi's work variables on the stack (locals) and
   in the work array (``avoid_stack``), at -O1, -Og and -O0: the compiler's CPU seconds per piece
   and the run time per call of each library, beside CasADi's virtual machine (no compile).
3. **Simulation** (``--simulation``): the simulations of the examples (the motor PD loop on
   the rigid and on the elastic plan of ``examples/panda_rigid_vs_elastic.py``, the open-loop
   check of the main example) with the
   default integrator of ``ocp.simulate`` (DOP853 at its tolerances) and with Radau (the
   previous default), and the plan's signals per call from ``Solution.evaluate`` against
   ``ocp.simulate.PlanInterpolant``.

Writes benchmarks/results/cold_start.md and .json.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.cold_start")

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parent.parent


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


#: the library each run loads; the full build's flags are the clone's (its build lines say)
RUNS = (("cold", "empty"), ("rerun", "the -O0 library, the full build running"),
        ("warm", "the full build's library"))


def _background_done(cache: Path, timeout: float = 1800.0) -> float:
    """Seconds until no background build is left in ``cache`` (its staging directories gone)."""
    t0 = time.perf_counter()
    while list(cache.glob(".*.build*")) and time.perf_counter() - t0 < timeout:
        time.sleep(0.5)
    return time.perf_counter() - t0


def process_runs(repeat: int) -> dict:
    """The example in a fresh clone: cold (empty cache), a rerun at once (the background
    build still running) and a warm run once it is in place, ``repeat`` times each."""
    work = Path(tempfile.mkdtemp(prefix="pga-casadi-cold-start-"))
    clone = work / "clone"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=clone, check=True,
                            capture_output=True, text=True).stdout.strip()
    runs = []
    for r in range(repeat):
        cache = work / f"cache{r}"
        env = {**os.environ, "PGA_CASADI_CACHE": str(cache), "PYTHONPATH": str(clone)}
        env.pop("PGA_CASADI_QUICK_BUILD", None)  # the default a user has
        cold_start = time.perf_counter()
        for label, _ in RUNS:
            if label == "warm":
                background = _background_done(cache)
                runs[-1]["background_ready_seconds"] = time.perf_counter() - cold_start
                runs[-1]["waited_seconds"] = background
            out = work / f"out_{label}{r}"
            load_before = os.getloadavg()[0]
            cpu0, t0 = _children_cpu(), time.perf_counter()
            run = subprocess.run([sys.executable, "examples/panda_min_time.py", "--out", str(out)],
                                 env=env, cwd=clone, capture_output=True, text=True)
            wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
            # the temporary cache directory as <cache>
            lines = [line.replace(str(cache), "<cache>")
                     for line in run.stdout.splitlines() + run.stderr.splitlines()]
            row = {"run": label, "wall_seconds": wall, "cpu_seconds": cpu, "status": run.returncode,
                   "load_before": load_before, "load_after": os.getloadavg()[0],
                   "build_lines": [line for line in lines if line.startswith(("compiling ",
                                                                              "compiled "))],
                   "plan_lines": [line for line in lines if line.startswith("plan:")]}
            if run.returncode:
                row["stderr_tail"] = run.stderr[-2000:]
            else:
                check = json.loads((out / "check.json").read_text())
                row.update({key: check[key] for key in ("solve_seconds", "build_seconds",
                                                        "iterations", "T")})
                row["wall_minus_solve_seconds"] = wall - check["solve_seconds"]
                # the example's own clock starts after its imports and stops before it writes
                row["import_seconds"] = wall - check["wall_seconds"]
                row["checks_and_figures_seconds"] = (check["wall_seconds"] - check["build_seconds"]
                                                     - check["solve_seconds"])
            print(json.dumps(row), flush=True)
            runs.append(row)
    return {"commit": commit, "runs": runs, "cache": work / f"cache{repeat - 1}"}


def _per_call_us(functions: dict, args, rounds: int = 15, calls: int = 50) -> dict:
    """Run time per call of each function [us]: rounds of ``calls`` calls, alternating between
    the functions, the fastest round of each (the load of a shared machine only adds)."""
    best = dict.fromkeys(functions, float("inf"))
    for _ in range(rounds):
        for label, function in functions.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                function(*args)
            best[label] = min(best[label], 1e6 * (time.perf_counter() - t0) / calls)
    return best


def compile_levers() -> list:
    """Each point derivative of the example's elastic plan compiled with each code-generation
    variant: compiler CPU seconds and run time per call (module docstring, part 2)."""
    import casadi as ca

    from ocp import panda
    from pga_casadi.codegen import LIBRARY_FLAGS, compile_c, default_compiler

    problem = panda.min_time_problem(100, robot=panda.panda_robot(), compile=False)
    problem._D = problem._scale()  # what _build computes before the stage functions
    functions = problem._stage_functions()["point_derivatives"]()
    compiler, work = default_compiler(), Path(tempfile.mkdtemp(prefix="pga-casadi-levers-"))
    rows = []
    rng = np.random.default_rng(0)
    for f in functions:
        args = [rng.random(f.size_in(i)) for i in range(f.n_in())]
        row = {"function": f.name(), "instructions": f.n_instructions(), "variants": []}
        loaded = {"virtual machine": f}
        for avoid_stack in (False, True):
            generator = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False,
                                                           "avoid_stack": avoid_stack})
            generator.add(f)
            c_file = work / f"{f.name()}_{int(avoid_stack)}.c"
            c_file.write_text(generator.dump())
            for level in ("-O1", "-Og", "-O0"):
                library = work / f"{f.name()}_{int(avoid_stack)}{level}.so"
                cpu0 = _children_cpu()
                compile_c([c_file], library, flags=(level, *LIBRARY_FLAGS), compiler=compiler)
                cpu = _children_cpu() - cpu0
                loaded[(avoid_stack, level)] = ca.external(f.name(), str(library))
                row["variants"].append({"avoid_stack": avoid_stack, "flags": level,
                                        "compile_cpu_seconds": cpu})
        per_call = _per_call_us(loaded, args)
        row["virtual_machine_us"] = per_call["virtual machine"]
        for variant in row["variants"]:
            variant["us_per_call"] = per_call[(variant["avoid_stack"], variant["flags"])]
            print(json.dumps({"function": f.name(), **variant}), flush=True)
        rows.append(row)
    return rows


def simulation_levers() -> dict:
    """The example's simulations with each integrator and the cost of the plan's signals
    (module docstring, part 3)."""
    import ocp
    from ocp import panda
    from ocp.simulate import PlanInterpolant, track

    sys.path.insert(0, str(ROOT / "examples"))
    import panda_rigid_vs_elastic as example

    robot, sea = panda.panda_robot(), panda.compliant_sea()
    plans = {"elastic": panda.min_time_problem(100, robot=robot, sea=sea).solve(),
             "rigid": panda.min_time_problem(100, robot=robot, sea=panda.rigid_sea()).solve()}
    plant = ocp.ElasticJointPlant(robot, sea)
    elastic = plans["elastic"]
    t = np.random.default_rng(1).uniform(0.0, elastic.T, 200)
    signals = PlanInterpolant(elastic, ("u", "theta", "dtheta"))
    t0 = time.perf_counter()
    for ti in t:
        elastic.evaluate([ti])
    evaluate_us = 1e6 * (time.perf_counter() - t0) / t.size
    t0 = time.perf_counter()
    for ti in t:
        signals(ti)
    interpolant_us = 1e6 * (time.perf_counter() - t0) / t.size
    out = {"evaluate_us_per_call": evaluate_us, "interpolant_us_per_call": interpolant_us,
           "runs": []}
    settings = (("DOP853 (default)", None, None), ("Radau", "Radau", None))
    for label, method, _ in settings:
        def tracked(*args, method=method, **kwargs):
            return track(*args, method=method, **kwargs)

        example.track = tracked  # the example's motor loop with this integrator
        for plan in ("rigid", "elastic"):
            cpu0, t0 = time.process_time(), time.perf_counter()
            run = example.execute(plans[plan], plant, 0.6, knows_springs=plan == "elastic")
            row = {"integrator": label, "simulation": f"motor PD loop, {plan} plan",
                   "wall_seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - cpu0,
                   "load": os.getloadavg()[0]}
            measured = example.measures(run, plans[plan], sea, 0.6)
            row["tracking_max_rad"] = measured["tracking_max_rad"]
            row["residual_amplitude_rad"] = measured["residual_amplitude_rad"]
            out["runs"].append(row)
            print(json.dumps(row), flush=True)
        cpu0, t0 = time.process_time(), time.perf_counter()
        sim = ocp.simulate(elastic, hold=0.3, method=method)
        row = {"integrator": label, "simulation": "open loop, elastic plan",
               "wall_seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - cpu0,
               "load": os.getloadavg()[0], "deviation_rad": sim.deviation,
               "residual_rad": sim.residual}
        out["runs"].append(row)
        print(json.dumps(row), flush=True)
    return out


def _earlier(results: dict, part: str) -> list:
    """The line that says a table is from an earlier run (its command), if it is."""
    command = results.get(f"{part}_command")
    return [f"From an earlier run: `{command}`.", ""] if command else []


def write(results: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "cold_start.json").write_text(json.dumps(results, indent=2) + "\n")
    lines = ["# The main example's first run and its levers", "",
             f"`{results['command']}` ({results['machine']}).", ""]
    process = results.get("process")
    if process:
        lines += [f"## The example as a process (fresh clone of {process['commit']})", "",
                  *_earlier(results, "process"),
                  "`python examples/panda_min_time.py` (its defaults), the cache empty, then "
                  "a rerun at once and a warm run once the background build at the full flags is in "
                  "place. "
                  "CPU: the process and the compilers it waited for (not the detached "
                  "background build). Wall minus solve: the wall time less the solve's own "
                  "`solve_seconds`; its parts from the example's check.json (the interpreter's "
                  "start and the imports, `build_seconds` with any compile, and the rest: the "
                  "guess, the active limits, verify, the ABA check, the figures).", "",
                  "| run | library | wall [s] | CPU [s] | solve [s] (iterations) | "
                  "wall - solve [s] | of it: start and imports / build / the rest [s] | "
                  "load before / after | status |",
                  "|---|---|---|---|---|---|---|---|---|"]
        libraries = dict(RUNS)
        for row in process["runs"]:
            if "solve_seconds" in row:
                solve = f"{row['solve_seconds']:.1f} ({row['iterations']})"
                rest = f"{row['wall_minus_solve_seconds']:.1f}"
                parts = (f"{row['import_seconds']:.1f} / {row['build_seconds']:.1f} / "
                         f"{row['checks_and_figures_seconds']:.1f}" if "import_seconds" in row else "-")
            else:
                solve = rest = parts = "-"
            lines.append(f"| {row['run']} | {libraries[row['run']]} | {row['wall_seconds']:.1f} | "
                         f"{row['cpu_seconds']:.1f} | {solve} | {rest} | {parts} | "
                         f"{row['load_before']:.1f} / {row['load_after']:.1f} | {row['status']} |")
        ready = [row["background_ready_seconds"] for row in process["runs"]
                 if "background_ready_seconds" in row]
        if ready:
            lines += ["", "The background build was in place "
                      + ", ".join(f"{t:.0f} s" for t in ready)
                      + " after the start of the cold run."]
        lines += ["", "What the first run printed:", ""]
        lines += [f"- `{line}`" for line in process["runs"][0]["build_lines"]]
        lines.append("")
    levers = results.get("compile")
    if levers:
        lines += ["## Compiling the point derivatives (elastic plan, one C file each)", "",
                  *_earlier(results, "compile"),
                  "CasADi's C code of each function, one point per call, of the point's own "
                  "variables y (the library now compiles the Jacobian and the Hessian in the "
                  "stage's variables and in vector lanes: `ocp.vector_code`, "
                  "`benchmarks/results/solve_levers.md` section 17).",
                  "",
                  "| function | instructions | variables | flags | compiler CPU [s] | "
                  "us per call | virtual machine us per call |", "|---|---|---|---|---|---|---|"]
        for row in levers:
            for v in row["variants"]:
                lines.append(f"| {row['function']} | {row['instructions']} | "
                             f"{'work array' if v['avoid_stack'] else 'stack'} | {v['flags']} | "
                             f"{v['compile_cpu_seconds']:.1f} | {v['us_per_call']:.0f} | "
                             f"{row['virtual_machine_us']:.0f} |")
        lines.append("")
    simulation = results.get("simulation")
    if simulation:
        lines += ["## The examples' simulations", "",
                  *_earlier(results, "simulation"),
                  f"The plan's signals at one time: `Solution.evaluate` "
                  f"{simulation['evaluate_us_per_call']:.0f} us, `PlanInterpolant` "
                  f"{simulation['interpolant_us_per_call']:.0f} us per call (both integrators "
                  "below use the interpolant).", "",
                  "| integrator | simulation | wall [s] | CPU [s] | load | error measure |",
                  "|---|---|---|---|---|---|"]
        for row in simulation["runs"]:
            if "deviation_rad" in row:
                measure = f"max abs(q - q_plan) {row['deviation_rad']:.1e} rad"
            else:
                measure = (f"tracking {row['tracking_max_rad']:.2e} rad, residual "
                           f"{row['residual_amplitude_rad']:.1e} rad")
            lines.append(f"| {row['integrator']} | {row['simulation']} | {row['wall_seconds']:.2f} | "
                         f"{row['cpu_seconds']:.2f} | {row['load']:.1f} | {measure} |")
        lines.append("")
    (out / "cold_start.md").write_text("\n".join(lines))
    print("wrote", out / "cold_start.md")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="cold + warm process runs")
    for part in ("process", "compile", "simulation"):
        parser.add_argument(f"--{part}", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args(argv)
    command = "python -m benchmarks.cold_start" + (" " + " ".join(argv or sys.argv[1:])).rstrip()
    results = {"command": command,
               "machine": f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}"}
    if args.process:
        results["process"] = process_runs(args.repeat)
        if not args.simulation:
            results["process"].pop("cache")
    if args.compile:
        results["compile"] = compile_levers()
    if args.simulation:
        if args.process:  # the plans' libraries are in the cache the warm run used
            os.environ["PGA_CASADI_CACHE"] = str(results["process"].pop("cache"))
        results["simulation"] = simulation_levers()
    # a part not run keeps its table of the last run that measured it, with that command
    previous = Path(args.out) / "cold_start.json"
    if previous.exists():
        earlier = json.loads(previous.read_text())
        for part in ("process", "compile", "simulation"):
            if part not in results and part in earlier:
                results[part] = earlier[part]
                results[f"{part}_command"] = earlier.get(f"{part}_command", earlier["command"])
    write(results, Path(args.out))
    return results


if __name__ == "__main__":
    main()
