"""The ``pga-casadi`` command: export and info work, bad arguments give one line and status 2,
a failing compiler gives its message, the failing command and status 1."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import casadi as ca
import example_robot_data as erd
import numpy as np
import pinocchio as pin
import pytest

from pga_casadi.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _panda_urdf() -> str:
    return erd.load("panda").urdf


def test_info_lists_joints_lines_masses_and_instruction_counts(capsys):
    assert main(["info", "--robot", "panda", "--order", "1"]) == 0
    out = capsys.readouterr().out
    model = erd.load("panda").model  # the URDF, independent of our model code
    for j in range(1, 8):
        line = next(row for row in out.splitlines() if model.names[j] in row)
        assert "revolute" in line and "L0 = [" in line
        # link 7 carries the merged hand and fingers: 1.495522 kg (docs/reference/franka-panda.md)
        mass = 1.495522 if j == 7 else model.inertias[j].mass
        assert f"m = {mass:.4f} kg" in line
    # joint 2 of the Panda: axis y through (0, 0, 0.333) -> L = e31 - 0.333 e01 (paper Sect. 4.1)
    assert "+0.0000 +1.0000 +0.0000 -0.3330 +0.0000 +0.0000" in out
    assert "order 0:" in out and "order 1:" in out and "order 2:" not in out
    assert "mul" in out and "instructions" in out


def test_export_writes_compiled_library_with_the_robot_numbers(tmp_path, capsys):
    status = main(["export", "--robot", "panda", "--order", "0", "--out", str(tmp_path),
                   "--opt-level", "1"])
    assert status == 0
    out = capsys.readouterr().out
    lib = tmp_path / "libpanda_inverse_dynamics.so"
    assert str(lib) in out and "sz_w=" in out
    f = ca.external("panda_inverse_dynamics", str(lib))
    model = erd.load("panda").model
    model = pin.buildReducedModel(model, [8, 9], pin.neutral(model))  # lock the fingers
    rng = np.random.default_rng(2)
    q, dq, ddq = rng.uniform(-1, 1, (3, 7))
    tau = np.array(f(q, dq, ddq)).ravel()
    np.testing.assert_allclose(tau, pin.rnea(model, model.createData(), q, dq, ddq), atol=1e-10)


def test_export_from_urdf_with_locks_and_jacobians_no_compile(tmp_path, capsys):
    """The sources alone (no library), for the URDF with the fingers locked: compiled here, the
    Jacobian function gives tau, tau' and their Jacobians of Pinocchio's reduced model."""
    argv = ["export", "--urdf", _panda_urdf(), "--lock", "panda_finger_joint1",
            "panda_finger_joint2", "--order", "1", "--out", str(tmp_path), "--name", "arm",
            "--jacobians", "--no-compile"]
    assert main(argv) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["README.md", "arm.c", "arm.h"]
    assert "arm_jac" in capsys.readouterr().out
    lib = tmp_path / "libarm.so"
    subprocess.run(["cc", "-std=c99", "-O0", "-fPIC", "-shared", str(tmp_path / "arm.c"), "-lm",
                    "-o", str(lib)], check=True)
    f = ca.external("arm_jac", str(lib))
    model = pin.buildReducedModel(erd.load("panda").model, [8, 9], pin.neutral(erd.load("panda").model))
    data = model.createData()
    rng = np.random.default_rng(5)
    q, dq, ddq, d3q = rng.uniform(-1, 1, (4, 7))
    out = [np.array(x) for x in f(q, dq, ddq, d3q)]
    tau, dtau, jac = out[0].ravel(), out[1].ravel(), dict(zip(["q", "dq", "ddq", "d3q"], out[2:6]))
    dtau_dq, dtau_dv, M = (np.array(x) for x in pin.computeRNEADerivatives(model, data, q, dq, ddq))
    M = np.triu(M) + np.triu(M, 1).T
    np.testing.assert_allclose(tau, pin.rnea(model, data, q, dq, ddq), atol=1e-10)
    np.testing.assert_allclose(dtau, dtau_dq @ dq + dtau_dv @ ddq + M @ d3q, atol=1e-9)
    np.testing.assert_allclose(jac["q"], dtau_dq, atol=1e-9)
    np.testing.assert_allclose(jac["dq"], dtau_dv, atol=1e-9)
    np.testing.assert_allclose(jac["ddq"], M, atol=1e-9)
    np.testing.assert_array_equal(jac["d3q"], 0.0)


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["export", "--robot", "panda", "--order", "12", "--out", "x"],
         "order 12 is above the largest supported, 9"),
        (["export", "--robot", "panda", "--order", "two", "--out", "x"], "integer"),
        (["export", "--robot", "panda", "--order", "1"], "--out"),
        (["export", "--robot", "panda", "--urdf", "a.urdf", "--order", "1", "--out", "x"],
         "not allowed with"),
        (["export", "--order", "1", "--out", "x"], "one of the arguments --robot --urdf"),
        (["export", "--robot", "no_such_robot", "--order", "1", "--out", "x"], "no_such_robot"),
        (["export", "--robot", "panda", "--lock", "elbow", "--order", "1", "--out", "x"],
         "elbow"),
        (["info", "--urdf", "/no/such/file.urdf"], "/no/such/file.urdf"),
        (["export", "--robot", "panda", "--order", "1", "--out", "x", "--name", "9lives"],
         "name"),
        (["frobnicate"], "invalid choice"),
        ([], "required"),
    ],
)
def test_bad_arguments_give_one_line_and_status_2(argv, expected, capsys):
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("pga-casadi") and "error:" in lines[0]
    assert expected in lines[0]
    assert captured.out == ""


def test_failing_compiler_reports_its_command(tmp_path, capsys):
    fake = tmp_path / "badcc"
    fake.write_text("#!/bin/sh\necho 'badcc: internal compiler error' >&2\nexit 4\n")
    fake.chmod(0o755)
    status = main(["export", "--robot", "panda", "--order", "0", "--out", str(tmp_path / "o"),
                   "--compiler", str(fake)])
    assert status == 1
    err = capsys.readouterr().err
    assert "compiler error" in err and "internal compiler error" in err
    assert f"{fake} -O3 -fPIC -shared" in err


def test_module_entry_point_exit_status():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = [sys.executable, "-m", "pga_casadi.cli"]
    bad = subprocess.run([*run, "info", "--robot"], capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and "expected one argument" in bad.stderr
    good = subprocess.run([*run, "--help"], capture_output=True, text=True, env=env)
    assert good.returncode == 0 and "export" in good.stdout and "info" in good.stdout


def test_subcommands_come_from_the_entry_point_group(tmp_path, monkeypatch, capsys):
    """A distribution declaring ``pga_casadi.commands`` adds a subcommand: listed in the help,
    called with the rest of the arguments, its status returned."""
    dist = tmp_path / "demo_commands-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: demo-commands\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[pga_casadi.commands]\ndemo = demo_command:main\n")
    (tmp_path / "demo_command.py").write_text(
        "def main(argv):\n    print('demo got', argv)\n    return 7\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert main(["demo", "a", "--b"]) == 7
    assert "demo got ['a', '--b']" in capsys.readouterr().out
    assert main(["--help"]) == 0
    assert "demo" in capsys.readouterr().out


def test_the_core_imports_nothing_of_the_planner():
    """Every module of pga_casadi imports without ocp; the study subcommand is an entry point
    of the project's metadata, not an import of the command."""
    code = ("import importlib, pkgutil, sys, pga_casadi\n"
            "for m in pkgutil.walk_packages(pga_casadi.__path__, 'pga_casadi.'):\n"
            "    importlib.import_module(m.name)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'ocp'))")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert run.stdout.strip() == "[]"
    tomllib = pytest.importorskip("tomllib" if sys.version_info >= (3, 11) else "tomli")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["entry-points"]["pga_casadi.commands"] == {"study": "ocp.study.cli:main"}


def test_importing_the_library_leaves_scipy_to_the_functions_that_use_it():
    """``import pga_casadi, ocp`` imports no scipy (0.3 s of import time for ``scipy.linalg``
    alone): the base parameters, the plant's simulation and the MPC import it when called."""
    code = ("import sys, pga_casadi, ocp\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True)
    assert run.stdout.strip() == "[]"
