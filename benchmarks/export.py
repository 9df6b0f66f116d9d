"""C export: code generation and compile times, library size, and the per-call time in a C loop.

Measured, for the Panda at order 2 (tau, tau', tau'') and a 30-joint generated chain
(``pga_casadi.testing.chains.random_chain(30)``, every third joint prismatic) at order 2:

* code generation time (``export_c`` without compiling: SX graph, cse, C source, header);
  also for the Panda with ``jacobians=True`` (the function and its 15 Jacobian blocks), as one
  function and split per link (``split=True``);
* compile time of ``lib<name>.so`` with ``cc -O3 -fPIC -shared`` and with ``-O0``;
* ``.so`` size;
* per-call time of the compiled order-2 Panda function called through the shared library in a
  C loop: the median of 5 runs of ``--calls`` (default 100000) calls, side by side with the
  baseline, CasADi forward AD (``jtimes``) of the independent RNEA
  (``pga_casadi.baselines.rnea.ad_inverse_dynamics``), exported, compiled and timed the same way
  with the runs interleaved; and the same PGA function built with ``-O0`` (the price of the
  fast compile).

Writes ``benchmarks/results/export.json`` and ``benchmarks/results/export.md``.

    python -m benchmarks.export [--calls 100000] [--runs 5] [--skip-chain-o3]
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.export")

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca

import pga_casadi as pc
from pga_casadi.baselines.rnea import ad_inverse_dynamics
from pga_casadi.codegen import LIBRARY_FLAGS, compile_c, export_c
from pga_casadi.testing.chains import random_chain

from .ctiming import compiler_version

RESULTS = Path(__file__).resolve().parent / "results"

# The timing loop: one input entry changes every call (the work cannot be hoisted), and a sum
# of an output keeps the calls alive. Called through the shared library, as a user would.
LOOP_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include HEADER

int main(int argc, char* argv[]) {
  long calls = argc > 1 ? atol(argv[1]) : 100000, c;
  casadi_real x[5][7], y[3][7], sum = 0;
  const casadi_real* arg[FN_SZ_ARG > 5 ? FN_SZ_ARG : 5];
  casadi_real* res[FN_SZ_RES > 3 ? FN_SZ_RES : 3];
  casadi_int iw[FN_SZ_IW + 1];
  casadi_real w[FN_SZ_W + 1];
  struct timespec t0, t1;
  int i, k;
  for (k = 0; k < 5; ++k) {
    for (i = 0; i < 7; ++i) x[k][i] = 0.1 * (i + 1) - 0.05 * k;
    arg[k] = x[k];
  }
  for (k = 0; k < 3; ++k) res[k] = y[k];
  for (c = 0; c < 1000; ++c) FN(arg, res, iw, w, 0); /* warm up */
  clock_gettime(CLOCK_MONOTONIC, &t0);
  for (c = 0; c < calls; ++c) {
    x[0][c % 7] += 1e-9;
    FN(arg, res, iw, w, 0);
    sum += y[2][0];
  }
  clock_gettime(CLOCK_MONOTONIC, &t1);
  printf("%.3f %.17g\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / calls, sum);
  return 0;
}
"""


def _loop_binary(export, build: Path) -> Path:
    """The timing loop linked against ``lib<name>.so`` (rpath to its directory)."""
    source = build / f"loop_{export.name}.c"
    source.write_text(LOOP_C)
    binary = build / f"loop_{export.name}"
    fn = export.name
    flags = [
        "-std=c99", "-O2", f"-DHEADER=\"{fn}.h\"", f"-DFN={fn}", f"-DFN_SZ_ARG={fn}_SZ_ARG",
        f"-DFN_SZ_RES={fn}_SZ_RES", f"-DFN_SZ_IW={fn}_SZ_IW", f"-DFN_SZ_W={fn}_SZ_W",
        f"-I{export.directory}",
    ]
    libs = [f"-L{export.directory}", f"-l{fn}", f"-Wl,-rpath,{export.directory}", "-lm"]
    compile_c([source], binary, flags=flags, libraries=libs)
    return binary


def _ns_per_call(binary: Path, calls: int) -> float:
    out = subprocess.run([str(binary), str(calls)], capture_output=True, text=True, check=True)
    return float(out.stdout.split()[0])


def _export_row(label: str, target, build: Path, optimizations, name: str,
                jacobians: bool = False, split: bool = False) -> tuple:
    """Generate once (timed), then compile at each optimisation level (timed)."""
    gen = export_c(target, build / name, name=name, compile=False, jacobians=jacobians,
                   split=split)
    row = {
        "model": label,
        # a split Function is an MX graph of calls: count the SX instructions of what it calls
        "instructions": sum(sum(g.n_instructions() for g in f.find_functions()) if split
                            else f.n_instructions() for f in gen.functions),
        "source_kB": round(gen.source.stat().st_size / 1024, 1),
        "codegen_seconds": round(gen.codegen_seconds, 3),
    }
    for opt in optimizations:
        library = build / name / f"lib{name}{opt}.so"
        _, seconds = compile_c([gen.source], library, flags=(opt, *LIBRARY_FLAGS))
        row[f"compile{opt}_seconds"] = round(seconds, 2)
        row[f"so{opt}_kB"] = round(library.stat().st_size / 1024, 1)
    return gen, row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100_000)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--chain", type=int, default=30, help="joints of the generated chain")
    parser.add_argument("--skip-chain-o3", action="store_true",
                        help="compile the chain at -O0 only (its -O3 compile takes a minute)")
    parser.add_argument("--jacobians-o3", action="store_true",
                        help="also compile the Panda with Jacobians at -O3 (two minutes)")
    args = parser.parse_args(argv)
    if args.calls < 100_000 or args.runs < 5:
        parser.error("the reported figure is the median of >= 5 runs of >= 100000 calls")

    panda = pc.RobotModel.from_example_robot_data("panda")
    chain = pc.RobotModel.from_pinocchio(random_chain(args.chain, seed=0))
    rows = []
    with tempfile.TemporaryDirectory(prefix="pga_export_bench_") as tmp:
        build = Path(tmp)
        _, row = _export_row("Panda (7), order 2", panda, build, ("-O3", "-O0"), "panda_o2")
        rows.append(row)
        ad = ad_inverse_dynamics(panda.pinocchio_model, order=2)
        _, row = _export_row("Panda (7), order 2, AD of RNEA (baseline)", ad, build,
                             ("-O3", "-O0"), "panda_ad")
        rows.append(row)
        jac_opts = ("-O3", "-O0") if args.jacobians_o3 else ("-O0",)
        _, row = _export_row("Panda (7), order 2, with all Jacobians", panda, build, jac_opts,
                             "panda_o2_jac", jacobians=True)
        rows.append(row)
        _, row = _export_row("Panda (7), order 2, with all Jacobians, split per link", panda,
                             build, ("-O3", "-O0"), "panda_o2_jac_split", jacobians=True,
                             split=True)
        rows.append(row)
        chain_opts = ("-O0",) if args.skip_chain_o3 else ("-O3", "-O0")
        _, row = _export_row(f"chain ({args.chain}), order 2", chain, build, chain_opts,
                             f"chain{args.chain}_o2")
        rows.append(row)
        _, row = _export_row(f"chain ({args.chain}), order 2, split per link", chain, build,
                             ("-O3", "-O0"), f"chain{args.chain}_o2_split", split=True)
        rows.append(row)
        _, row = _export_row("Panda (7), order 2, split per link", panda, build, ("-O3", "-O0"),
                             "panda_o2_split", split=True)
        rows.append(row)

        # Per-call time: the libraries as export_c builds them (-O3), runs interleaved.
        ours = export_c(panda, build / "time_pga", name="pga_panda")
        base = export_c(ad, build / "time_ad", name="ad_panda")
        ours_o0 = export_c(panda, build / "time_pga_o0", name="pga_panda_o0", optimization="-O0")
        ours_split = export_c(panda, build / "time_pga_split", name="pga_panda_split", split=True)
        bins = {"pga": _loop_binary(ours, build), "ad": _loop_binary(base, build),
                "pga_O0": _loop_binary(ours_o0, build), "pga_split": _loop_binary(ours_split, build)}
        samples = {key: [] for key in bins}
        for _ in range(args.runs):
            for key, binary in bins.items():
                samples[key].append(_ns_per_call(binary, args.calls))
        so_kB = round(ours.library.stat().st_size / 1024, 1)

    timing = {
        "calls_per_run": args.calls,
        "runs": args.runs,
        "pga_ns_per_call": samples["pga"],
        "ad_rnea_ns_per_call": samples["ad"],
        "pga_median_ns": statistics.median(samples["pga"]),
        "ad_rnea_median_ns": statistics.median(samples["ad"]),
        "pga_O0_ns_per_call": samples["pga_O0"],
        "pga_O0_median_ns": statistics.median(samples["pga_O0"]),
        "pga_split_ns_per_call": samples["pga_split"],
        "pga_split_median_ns": statistics.median(samples["pga_split"]),
    }
    timing["ratio_ad_over_pga"] = round(timing["ad_rnea_median_ns"] / timing["pga_median_ns"], 2)
    cc_version = compiler_version()
    report = {
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "python": sys.version.split()[0], "casadi": ca.__version__,
                    "compiler": cc_version, "date": time.strftime("%Y-%m-%d %H:%M UTC",
                                                                    time.gmtime())},
        "export": rows,
        "panda_order2_library_kB": so_kB,
        "panda_order2_call": timing,
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "export.json").write_text(json.dumps(report, indent=2) + "\n")
    markdown = _markdown(report)
    (RESULTS / "export.md").write_text(markdown)
    print(markdown)
    return 0


def _markdown(report: dict) -> str:
    rows = report["export"]
    opts = ["-O3", "-O0"]
    head = ("| model | SX instructions | C source (kB) | codegen (s) | "
            + " | ".join(f"compile {o} (s) | .so {o} (kB)" for o in opts) + " |")
    lines = [
        "# C export: generation, compile and call times",
        "",
        f"{report['machine']['compiler']}, CasADi {report['machine']['casadi']}, "
        f"{report['machine']['date']}; `cc <opt> -fPIC -shared`. Machine: 2 shared cores.",
        "",
        head,
        "|" + "---|" * (4 + 2 * len(opts)),
    ]
    for r in rows:
        cells = [r["model"], str(r["instructions"]), str(r["source_kB"]), str(r["codegen_seconds"])]
        for o in opts:
            cells += [str(r.get(f"compile{o}_seconds", "not run")), str(r.get(f"so{o}_kB", "-"))]
        lines.append("| " + " | ".join(cells) + " |")
    t = report["panda_order2_call"]
    lines += [
        "",
        f"Per call, Panda order 2 (tau, tau', tau''), `-O3` shared library called in a C loop, "
        f"median of {t['runs']} runs of {t['calls_per_run']} calls (runs interleaved):",
        "",
        "| function | median (ns/call) | runs (ns/call) | ratio to PGA |",
        "|---|---|---|---|",
        f"| PGA (pga_casadi.inverse_dynamics) | {t['pga_median_ns']:.0f} | "
        f"{', '.join(f'{v:.0f}' for v in t['pga_ns_per_call'])} | 1.00 |",
        f"| CasADi AD of RNEA (baseline) | {t['ad_rnea_median_ns']:.0f} | "
        f"{', '.join(f'{v:.0f}' for v in t['ad_rnea_ns_per_call'])} | "
        f"{t['ratio_ad_over_pga']:.2f} |",
        f"| PGA, library built with -O0 | {t['pga_O0_median_ns']:.0f} | "
        f"{', '.join(f'{v:.0f}' for v in t['pga_O0_ns_per_call'])} | "
        f"{t['pga_O0_median_ns'] / t['pga_median_ns']:.2f} |",
        f"| PGA, split per link (`split=True`) | {t['pga_split_median_ns']:.0f} | "
        f"{', '.join(f'{v:.0f}' for v in t['pga_split_ns_per_call'])} | "
        f"{t['pga_split_median_ns'] / t['pga_median_ns']:.2f} |",
        "",
        f"Library size (Panda order 2, -O3): {report['panda_order2_library_kB']} kB.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
