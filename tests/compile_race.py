"""Two processes that call ``compile_functions`` on one cold cache at the same time (the
workers of a study): the script they run and how they are started."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import ocp
import ocp.compiled

SCRIPT = """
import logging, sys, time
import casadi as ca
from ocp.compiled import compile_functions
logging.basicConfig(level=logging.INFO, format="%(message)s")
def build():
    time.sleep(1.0)  # a slow build, so that the second process arrives during it
    x = ca.SX.sym("x", 2)
    return [ca.Function("f_locked", [x], [ca.sin(x) * x[0]])]
r = compile_functions(build, ["f_locked"], "key", "locked", cache_dir=sys.argv[1])
print(r.compiled, " ".join(r.flags), float(r.functions["f_locked"]([0.5, 2.0])[1]))
"""


def build_twice_at_once(tmp_path: Path, quick: bool) -> tuple[list, Path]:
    """Start two processes of :data:`SCRIPT` on the cache ``tmp_path / "cache"`` with the
    quick build on or off; returns their ``(returncode, stdout fields, stderr)`` and the cache.
    Each prints whether it compiled, the flags of the library it loaded and f(0.5, 2)[1]."""
    script = tmp_path / "build.py"
    script.write_text(SCRIPT)
    cache = tmp_path / "cache"
    env = {**os.environ, "PYTHONPATH": str(Path(ocp.__file__).parents[1]),
           ocp.compiled.ENV_QUICK: "1" if quick else "0"}
    procs = [subprocess.Popen([sys.executable, str(script), str(cache)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outputs = [p.communicate(timeout=120) for p in procs]
    return [(p.returncode, out.split(), err) for p, (out, err) in zip(procs, outputs)], cache
