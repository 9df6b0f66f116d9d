"""Run the gallery's examples and record what the gallery shows: their printed output and figures.

    python docs/gallery/run_examples.py               # every example (an hour or more on 2 cores)
    python docs/gallery/run_examples.py panda_throw   # one or a few, by name

For each example this runs, from the repository root, exactly the command its gallery page
states (:data:`EXAMPLES`), writes what it prints (stdout and stderr) to
``docs/gallery/output/<name>.txt`` and copies the figures it drew under ``results/`` to the
committed copies in ``docs/figures/`` (an example that draws none gets a picture of its output
as its thumbnail, ``docs/gallery/thumbnails/<name>.png``; ``--thumbnails`` re-draws those from
the recorded outputs without running anything). The documentation build never runs an example;
it shows these files. An example that fails leaves its recorded output and figures as they were
and makes the exit status 1.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
OUTPUT = REPO / "docs" / "gallery" / "output"
THUMBNAILS = REPO / "docs" / "gallery" / "thumbnails"
FIGURES = REPO / "docs" / "figures"

#: name: (command run from the repository root, {figure it writes: committed copy in docs/figures})
EXAMPLES: dict[str, tuple[str, dict[str, str]]] = {
    "paper_validation": ("python examples/paper_validation.py", {
        f"results/paper_validation/paper_{k}.png": f"paper_{k}.png"
        for k in ("tau", "dtau", "ddtau", "errors")}),
    "panda_min_time": ("python examples/panda_min_time.py --all-figures", {
        f"results/panda_min_time/{k}.png": f"panda_{k}.png"
        for k in ("active_limits", "q_theta", "motor_torque", "deflection", "motor_velocity")}),
    "panda_rigid_vs_elastic": ("python examples/panda_rigid_vs_elastic.py", {
        "results/panda_rigid_vs_elastic/execution.png": "panda_execution.png"}),
    "panda_throw": ("python examples/panda_throw.py", {"results/panda_throw/throw.png": "panda_throw.png"}),
    "panda_pick_place": ("python examples/panda_pick_place.py",
                         {"results/panda_pick_place/path.png": "panda_pick_place.png"}),
    "panda_vibration": ("python examples/panda_vibration.py", {
        "results/panda_vibration/vibration.png": "panda_vibration.png",
        "results/panda_vibration/tracking.png": "panda_tracking.png"}),
    "ur5_min_energy": ("python examples/ur5_min_energy.py", {
        "results/ur5_min_energy/motor_torque.png": "ur5_motor_torque.png",
        "results/ur5_min_energy/motor_velocity.png": "ur5_motor_velocity.png"}),
    "panda_stiffness_sweep": ("python examples/panda_stiffness_sweep.py", {}),
    "panda_stiffness_design": ("python examples/panda_stiffness_design.py", {}),
    "panda_stiffness_study": ("pga-casadi study run examples/panda_stiffness_study.toml", {
        "results/panda_stiffness_study/minimum_time.png": "panda_stiffness_study_time.png",
        "results/panda_stiffness_study/active_limits.png": "panda_stiffness_study_limits.png"}),
    "panda_mpc": ("python examples/panda_mpc.py --out results/panda_mpc", {
        f"results/panda_mpc/panda_mpc_{k}.png": f"panda_mpc_{k}.png"
        for k in ("tracking", "torque", "limits")}),
    "identify_sea": ("python examples/identify_sea.py --periods 4", {}),
    "c": ("cd examples/c && make && ./build/main 0.5", {}),
}


def thumbnail(text: str, path: Path, lines: int = 12) -> None:
    """A picture of the first ``lines`` lines of an example's output (of its Markdown table, if
    it prints one): the gallery thumbnail of an example that draws no figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    body = [line for line in text.splitlines() if not line.startswith("$ ")]
    table = [line for line in body if line.startswith("|")]  # the result, where it is a table
    shown = [line[:46] for line in (table or body)[:lines]]
    fig = plt.figure(figsize=(6.4, 4.0))
    fig.text(0.03, 0.96, "\n".join(shown), family="monospace", fontsize=12, va="top")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(name: str) -> bool:
    """Run one example; record its output and figures if it succeeds."""
    command, figures = EXAMPLES[name]
    env = dict(os.environ, PYTHONPATH=str(REPO), MPLBACKEND="Agg")
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    start = time.perf_counter()
    proc = subprocess.run(command, shell=True, cwd=REPO, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        print(f"{name}: FAILED ({proc.returncode}) after {seconds:.0f} s\n{proc.stdout}\n{proc.stderr}")
        return False
    OUTPUT.mkdir(parents=True, exist_ok=True)
    # the checkout's own path says nothing about the example: paths are shown from the root
    text = (proc.stdout + (proc.stderr if proc.stderr.strip() else "")).replace(f"{REPO}/", "")
    (OUTPUT / f"{name}.txt").write_text(f"$ {command}\n{text}", encoding="utf-8")
    for made, copy in figures.items():
        shutil.copyfile(REPO / made, FIGURES / copy)
    if not figures:
        thumbnail(text, THUMBNAILS / f"{name}.png")
    print(f"{name}: {seconds:.0f} s, output and {len(figures)} figure(s) recorded")
    return True


def main(argv=None) -> int:
    """Run the named examples (default all) in the order of :data:`EXAMPLES`."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="name",
                        help=f"examples to run (default all): {', '.join(EXAMPLES)}")
    parser.add_argument("--thumbnails", action="store_true",
                        help="only re-draw the thumbnails of the recorded outputs")
    args = parser.parse_args(argv)
    names = args.names or list(EXAMPLES)
    unknown = sorted(set(names) - set(EXAMPLES))
    if unknown:
        parser.error(f"no example named {', '.join(unknown)}; the examples: {', '.join(EXAMPLES)}")
    if args.thumbnails:
        for name in names:
            recorded = OUTPUT / f"{name}.txt"
            if not EXAMPLES[name][1] and recorded.exists():
                thumbnail(recorded.read_text(encoding="utf-8"), THUMBNAILS / f"{name}.png")
        return 0
    ok = [run(name) for name in EXAMPLES if name in names]
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
