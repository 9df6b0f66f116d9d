"""Embedded MPC (ocp.mpc): state conversion, C vs Python, closed loop, robustness statuses.

References: ocp.flat_maps (flat -> measured) for the round trip, Pinocchio's ABA and gravity for
the conversion and fallback torques, an independently simulated plant (Pinocchio ABA) for the
closed loop. The closed loop uses a 2-joint chain with a short horizon to stay fast; the Panda
with the default horizon runs in examples/panda_mpc.py and benchmarks/mpc.py.
"""

import numpy as np
import pinocchio as pin
import pytest

import ocp
import pga_casadi as pc
from ocp.mpc import (
    CompiledMPC,
    MPCController,
    MPCOptions,
    MPCStatus,
    TrackingMPC,
    closed_loop,
    flat_state_function,
    limit_report,
    rest_to_rest,
)
from pga_casadi.chains import random_chain


@pytest.fixture(scope="module")
def panda():
    return pc.RobotModel.from_example_robot_data("panda")


@pytest.fixture(scope="module")
def small():
    robot = pc.RobotModel.from_pinocchio(random_chain(2, 3))
    sea = ocp.SEAParameters(2, 500.0, 0.05, torque_limit=robot.effort_limit,
                            motor_velocity_limit=robot.velocity_limit,
                            spring_torque_limit=robot.effort_limit)
    mpc = TrackingMPC(robot, sea, MPCOptions(horizon=8))
    return robot, sea, mpc


@pytest.fixture(scope="module")
def compiled(small, tmp_path_factory):
    _, _, mpc = small
    return CompiledMPC.build(mpc, tmp_path_factory.mktemp("mpc_c"), name="small_mpc")


def test_state_conversion_round_trip_panda(panda):
    sea = ocp.SEAParameters(7, [3000, 3000, 2500, 2500, 1000, 1000, 1000],
                            [0.6057, 0.6057, 0.4625, 0.4625, 0.2055, 0.2055, 0.2055])
    F = ocp.flat_maps(panda, sea)
    conv = flat_state_function(panda, sea)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, dq, ddq, d3q, d4q = (rng.uniform(-1, 1, 7) * s for s in (1.5, 1.0, 3.0, 20.0, 100.0))
        theta, dtheta = (np.array(v).reshape(-1) for v in F(q, dq, ddq, d3q, d4q)[:2])
        x = np.array(conv(q, dq, theta, dtheta, np.zeros(7))).reshape(-1)
        np.testing.assert_allclose(x, np.concatenate([q, dq, ddq, d3q]), rtol=0, atol=1e-9)
        # q'' independently: Pinocchio's ABA under the spring torque
        ddq_pin = pin.aba(panda.pinocchio_model, panda.pinocchio_model.createData(),
                          panda.pinocchio_configuration(q), dq, sea.stiffness * (theta - q))
        np.testing.assert_allclose(x[14:21], ddq_pin, rtol=0, atol=1e-9)


def test_export_compiles_strict_and_links_only_libm(small, tmp_path):
    import subprocess

    from ocp.mpc import CFLAGS, export_mpc
    _, _, mpc = small
    paths = export_mpc(mpc, tmp_path, name="strict")
    main = tmp_path / "main.c"
    main.write_text('#include "strict.h"\n#include <math.h>\nstatic strict_memory m;\n'
                    'int main(void) { double y[8] = {0}, r[18] = {0}, u[2];\n'
                    '  y[0] = NAN; strict_init(&m);\n'
                    '  return strict_step(&m, y, r, u) == STRICT_BAD_MEASUREMENT ? 0 : 1; }\n')
    exe = tmp_path / "prog"
    proc = subprocess.run(["cc", *CFLAGS, str(main), str(paths["c"]), "-o", str(exe), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert subprocess.run([str(exe)]).returncode == 0


def test_c_and_python_agree_in_closed_loop(small, compiled):
    robot, sea, mpc = small
    plant = ocp.ElasticJointPlant(robot, sea)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.6, t_start=0.05)
    res = closed_loop(compiled, plant, ref, 0.3, mpc.dt, shadow=MPCController(mpc), substeps=4)
    assert res["shadow_status_equal"]
    assert res["shadow_max_du"] < 1e-8


def test_closed_loop_nominal_keeps_limits_and_tracks(small):
    """1 s closed loop, exact model (the flat chain is exact with the inner torque loop): every
    limit kept and the error stays within 5 mrad, i.e. below 1 % of the 0.5 rad motion (the
    residual comes from holding the inner torque over 1 ms, the sample of the inner loop)."""
    robot, sea, mpc = small
    plant = ocp.ElasticJointPlant(robot, sea)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.8, t_start=0.1)
    res = closed_loop(MPCController(mpc), plant, ref, 1.0, mpc.dt)
    rep = limit_report(mpc, plant, res)
    assert rep["worst_limit_violation"] == 0.0, rep
    assert rep["tracking_max_rad"] < 5e-3, rep
    assert np.all(res["status"] == MPCStatus.OK)


@pytest.mark.parametrize("kind", ["python", "c"])
def test_robustness_statuses(small, compiled, kind):
    robot, sea, mpc = small
    ctrl = MPCController(mpc) if kind == "python" else compiled
    ctrl.reset()
    model = robot.pinocchio_model
    data = model.createData()
    q = np.array([0.3, -0.2])
    g = pin.computeGeneralizedGravity(model, data, robot.pinocchio_configuration(q))
    y = np.concatenate([q, np.zeros(2), q + g / sea.stiffness, np.zeros(2)])
    window = np.tile(q, (mpc.horizon + 1, 1))
    bad = y.copy()
    bad[1] = np.nan
    u, st = ctrl.step(bad, window)  # no valid measurement yet: zero torque
    assert st == MPCStatus.BAD_MEASUREMENT and np.all(u == 0.0)
    u, st = ctrl.step(y, window)
    assert st == MPCStatus.OK and np.all(np.isfinite(u)) and np.all(np.abs(u) <= mpc.u_max)
    u, st = ctrl.step(bad, window)  # gravity torque at the last valid q
    assert st == MPCStatus.BAD_MEASUREMENT
    np.testing.assert_allclose(u, g, atol=1e-9)
    nan_ref = window.copy()
    nan_ref[3, 1] = np.inf
    y2 = y.copy()
    y2[6:] = [0.4, -0.1]  # motor velocities: the fallback damps them
    u, st = ctrl.step(y2, nan_ref)
    assert st == MPCStatus.BAD_REFERENCE
    np.testing.assert_allclose(u, np.clip(g - mpc.fallback_damping * y2[6:], -mpc.u_max, mpc.u_max),
                               atol=1e-9)
    # a reference beyond the joint range, near the limit: clipped, the MPC still runs
    ctrl.reset()
    q_far = np.array([robot.upper[0] - 0.02, -0.2])
    g_far = pin.computeGeneralizedGravity(model, data, robot.pinocchio_configuration(q_far))
    y_far = np.concatenate([q_far, np.zeros(2), q_far + g_far / sea.stiffness, np.zeros(2)])
    far = np.tile(q_far, (mpc.horizon + 1, 1))
    far[:, 0] = robot.upper[0] + 1.0
    u, st = ctrl.step(y_far, far)
    assert st == MPCStatus.REFERENCE_CLIPPED and np.all(np.abs(u) <= mpc.u_max)
    # the torque is the MPC's for the clipped window
    fresh = MPCController(mpc)
    u_clip, st_clip = fresh.step(y_far, np.clip(far, mpc.q_lower, mpc.q_upper))
    assert st_clip == MPCStatus.OK
    np.testing.assert_allclose(u, u_clip, atol=1e-8)


def test_failing_qp_falls_back(small):
    robot, sea, _ = small
    mpc = TrackingMPC(robot, sea, MPCOptions(horizon=4, qp_max_iter=1))
    ctrl = MPCController(mpc)
    q = np.array([0.3, -0.2])
    g = pin.computeGeneralizedGravity(robot.pinocchio_model, robot.pinocchio_model.createData(),
                                      robot.pinocchio_configuration(q))
    y = np.concatenate([q, np.zeros(2), q + g / sea.stiffness, np.zeros(2)])
    window = np.tile(q + 0.3, (5, 1))  # a cold QP needs more than one active-set iteration
    u, st = ctrl.step(y, window)
    assert st == MPCStatus.QP_FAILED
    np.testing.assert_allclose(u, g, atol=1e-9)


def test_bad_arguments(small):
    robot, sea, mpc = small
    ctrl = MPCController(mpc)
    with pytest.raises(ValueError, match="q_ref"):
        ctrl.step(np.zeros(8), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="measurement"):
        ctrl.step(np.zeros(5), np.zeros((mpc.horizon + 1, 2)))
    with pytest.raises(ValueError, match="horizon"):
        MPCOptions(horizon=1)
