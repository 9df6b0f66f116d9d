"""Embedded MPC (ocp.mpc): state conversion, C vs Python, closed loop, robustness statuses.

References: ocp.flat_maps (flat -> measured) for the round trip, Pinocchio's ABA and gravity for
the conversion and fallback torques, an independently simulated plant (Pinocchio ABA) for the
closed loop. The closed loop uses a 2-joint chain with a short horizon to stay fast; the Panda
with the default horizon runs in examples/panda_mpc.py and benchmarks/mpc.py.
"""

import ctypes
import math

import casadi as ca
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
from pga_casadi.testing.chains import random_chain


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
    """The exported controller is strict C99 (every warning an error), allocates nothing and
    holds no mutable static state (:func:`pga_casadi.codegen.check_plain_c`), and its shared
    library needs no symbol from outside libm (``nm -u``: no malloc, no printf, no I/O)."""
    import shutil
    import subprocess

    from ocp.mpc import compile_mpc, export_mpc
    from ocp.mpc.dualqp import CFLAGS
    from pga_casadi.codegen import check_plain_c
    _, _, mpc = small
    paths = export_mpc(mpc, tmp_path, name="strict")
    check_plain_c(paths.source.read_text())
    main = tmp_path / "main.c"
    main.write_text('#include "strict.h"\n#include <math.h>\nstatic strict_memory m;\n'
                    'int main(void) { double y[8] = {0}, r[18] = {0}, u[2];\n'
                    '  y[0] = NAN; if (strict_init(&m) != 0) return 2;\n'
                    '  return strict_step(&m, y, r, u) == STRICT_BAD_MEASUREMENT ? 0 : 1; }\n')
    exe = tmp_path / "prog"
    proc = subprocess.run(["cc", *CFLAGS, str(main), str(paths.source), "-o", str(exe), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert subprocess.run([str(exe)]).returncode == 0
    library = compile_mpc(paths.source)
    assert shutil.which("nm"), "binutils' nm is needed to list the library's symbols"
    undefined = subprocess.run(["nm", "-u", "-D", str(library)], capture_output=True, text=True,
                               check=True).stdout.split()
    names = {s.split("@")[0] for s in undefined if s not in ("U", "w")}
    libm = {"sqrt", "sin", "cos", "tan", "exp", "log", "pow", "fabs", "fmin", "fmax", "floor",
            "ceil", "atan2", "asin", "acos", "atan", "sinh", "cosh", "tanh", "copysign", "erf",
            "hypot", "sincos"}
    # GCC may emit these for array copies; every C environment has them, freestanding too
    freestanding = {"memcpy", "memmove", "memset", "memcmp"}
    # weak symbols the toolchain adds to every shared object (not calls of the controller)
    toolchain = {"__cxa_finalize", "_ITM_deregisterTMCloneTable", "_ITM_registerTMCloneTable",
                 "__gmon_start__"}
    assert names - libm - freestanding - toolchain == set(), names


def test_c_and_python_agree_in_closed_loop(small, compiled):
    robot, sea, mpc = small
    plant = ocp.ElasticJointPlant(robot, sea)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.6, t_start=0.05)
    res = closed_loop(compiled, plant, ref, 0.3, mpc.dt, shadow=MPCController(mpc))
    assert res.shadow_status_equal
    assert res.shadow_max_du < 1e-8


def test_closed_loop_nominal_keeps_limits_and_tracks(small):
    """1 s closed loop, exact model: every limit kept and the error below 0.5 mrad, 0.1 % of the
    0.5 rad motion (the flat chain is exact; what remains is the 1 ms hold of the inner loop's
    torque, which its flat-error feedback corrects)."""
    robot, sea, mpc = small
    plant = ocp.ElasticJointPlant(robot, sea)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.8, t_start=0.1)
    res = closed_loop(MPCController(mpc), plant, ref, 1.0, mpc.dt)
    rep = limit_report(mpc, plant, res)
    assert rep["worst_limit_violation"] == 0.0, rep
    assert rep["tracking_max_rad"] < 5e-4, rep
    assert np.all(res.status == MPCStatus.OK)


@pytest.fixture(scope="module")
def velocity_limited(small, tmp_path_factory):
    """The small chain with a motor-velocity limit of 1.2 rad/s: the reference below needs
    1.54 rad/s, so the MPC must leave it to keep the limit. Compiled C controller."""
    robot, _, _ = small
    sea = ocp.SEAParameters(2, 500.0, 0.05, torque_limit=robot.effort_limit,
                            motor_velocity_limit=[1.2, 1.2], spring_torque_limit=robot.effort_limit)
    mpc = TrackingMPC(robot, sea, MPCOptions(horizon=8))
    return sea, mpc, CompiledMPC.build(mpc, tmp_path_factory.mktemp("mpc_v"), name="vlim_mpc")


def test_closed_loop_c_with_mismatch_keeps_limits(small, velocity_limited):
    """The compiled controller in the loop with an unmodelled 0.5 kg payload at the last link and
    a stiffness 10 % below the model's, on a reference faster than the motor-velocity limit.
    Every limit holds on the simulated plant; the motion falls behind the reference by the
    area of the reference's speed above the limit: at least that above 1.2 rad/s, at most that
    above the 5 %-tightened 1.14 rad/s the MPC imposes at its samples (5 % leeway each way for
    the difference of link and motor speed, theta' - q' = tau' / K); after the motion the goal
    is reached to 1 mrad (the disturbance estimate removes the payload's static torque)."""
    robot, _, _ = small
    sea, mpc, ctrl = velocity_limited
    true_sea = ocp.SEAParameters(2, 0.9 * sea.stiffness, sea.motor_inertia)
    plant = ocp.ElasticJointPlant(robot, true_sea,
                                  pc.Payload(0.5, (0.0, 0.0, 0.05)).attach_pinocchio(robot.pinocchio_model))
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.8, t_start=0.1)
    assert np.max(np.abs(ref.dq)) > 1.5  # the reference itself breaks the limit
    ctrl.reset()
    res = closed_loop(ctrl, plant, ref, 1.2, mpc.dt)
    rep = limit_report(mpc, plant, res)
    assert np.all(res.status == MPCStatus.OK)
    assert rep["worst_limit_violation"] == 0.0, rep
    assert rep["limits"]["dtheta"] > 0.9, rep  # the limit is what shapes the motion
    speed, dt = np.abs(ref.dq), np.diff(ref.t)[:, None]

    def area_above(limit):  # trapezoidal rule, max over the joints
        f = np.maximum(speed - limit, 0.0)
        return float(np.max(np.sum(0.5 * (f[1:] + f[:-1]) * dt, axis=0)))
    lag_min, lag_max = area_above(1.2), area_above(0.95 * 1.2)
    assert 0.95 * lag_min <= rep["tracking_max_rad"] <= 1.05 * lag_max, (rep, lag_min, lag_max)
    final = res.x[-1, :2]
    np.testing.assert_allclose(final, 0.5 * np.ones(2), atol=1e-3)


def test_inner_loop_torque_on_the_plan_is_the_flat_map(small):
    """On the plan's own trajectory x_plan(t) = A(t) x0 + B(t) v0 the inner-loop feedback of the
    ``torque`` Function vanishes: its torque at x_plan(t) is the flat map's motor torque
    u(x_plan(t), v0) plus the disturbances (references: ocp.flat_maps, the chain in closed
    form)."""
    robot, sea, mpc = small
    F = ocp.flat_maps(robot, sea)
    rng = np.random.default_rng(5)
    x0 = [rng.uniform(-0.5, 0.5, 2), rng.uniform(-1, 1, 2), rng.uniform(-5, 5, 2),
          rng.uniform(-50, 50, 2)]
    v0 = rng.uniform(-300, 300, 2)
    d = rng.uniform(-0.3, 0.3, 4)
    for t in (0.0, 0.002, 0.005, 0.009):
        x_t = [sum(x0[m + i] * t**i / math.factorial(i) for i in range(4 - m))
               + v0 * t**(4 - m) / math.factorial(4 - m) for m in range(4)]
        u = np.array(F(*x_t, v0)[3]).reshape(-1) + d[:2] + d[2:]
        got = np.array(mpc.torque(np.concatenate(x_t), np.concatenate(x0), v0, t, d)).ravel()
        np.testing.assert_allclose(got, u, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("kind", ["python", "c"])
def test_robustness_statuses(small, compiled, kind):
    """Every status and its torque (the formulas written out with Pinocchio's gravity torque and
    the controller's own estimate, which :meth:`estimate` exposes in C and Python alike)."""
    robot, sea, mpc = small
    ctrl = MPCController(mpc) if kind == "python" else compiled
    ctrl.reset()
    model = robot.pinocchio_model
    data = model.createData()
    q = np.array([0.3, -0.2])
    g = pin.computeGeneralizedGravity(model, data, robot.pinocchio_configuration(q))
    y = np.concatenate([q, q + g / sea.stiffness])  # the encoders of the robot at rest
    window = np.tile(q, (mpc.horizon + 1, 1))
    bad = y.copy()
    bad[1] = np.nan
    u, st = ctrl.step(bad, window)  # no valid measurement yet: zero torque
    assert st == MPCStatus.BAD_MEASUREMENT and np.all(u == 0.0)
    assert np.all(np.isnan(ctrl.estimate))
    u, st = ctrl.step(y, window)
    assert st == MPCStatus.OK and np.all(np.isfinite(u)) and np.all(np.abs(u) <= mpc.u_max)
    # at rest on a resting reference the plan holds still: g(q), up to the pull of the torque
    # cost (weight_u = 1e-6 on (u / u_max)^2) towards zero, of relative size 1e-6
    np.testing.assert_allclose(u, g, rtol=1e-6, atol=0)
    u, st = ctrl.step(bad, window)  # gravity torque at the last valid q, plus d
    assert st == MPCStatus.BAD_MEASUREMENT
    d = ctrl.estimate[8:12]  # (d_l, d_m) of (q, dq, theta, dtheta, d_l, d_m, kappa)
    np.testing.assert_allclose(u, g + d[:2] + d[2:], atol=1e-9)
    nan_ref = window.copy()
    nan_ref[3, 1] = np.inf
    u, st = ctrl.step(y, nan_ref)
    assert st == MPCStatus.BAD_REFERENCE
    est = ctrl.estimate
    damped = g + est[8:10] + est[10:12] - mpc.fallback_damping * est[6:8]
    np.testing.assert_allclose(u, np.clip(damped, -mpc.u_max, mpc.u_max), atol=1e-9)
    # a reference beyond the joint range, near the limit: clipped, the MPC still runs
    ctrl.reset()
    q_far = np.array([robot.upper[0] - 0.02, -0.2])
    g_far = pin.computeGeneralizedGravity(model, data, robot.pinocchio_configuration(q_far))
    y_far = np.concatenate([q_far, q_far + g_far / sea.stiffness])
    far = np.tile(q_far, (mpc.horizon + 1, 1))
    far[:, 0] = robot.upper[0] + 1.0
    u, st = ctrl.step(y_far, far)
    assert st == MPCStatus.REFERENCE_CLIPPED and np.all(np.abs(u) <= mpc.u_max)
    # the torque is the MPC's for the clipped window
    fresh = MPCController(mpc)
    u_clip, st_clip = fresh.step(y_far, np.clip(far, mpc.q_lower, mpc.q_upper))
    assert st_clip == MPCStatus.OK
    np.testing.assert_allclose(u, u_clip, atol=1e-8)


@pytest.mark.parametrize("kind", ["python", "c"])
def test_spent_qp_budget_applies_the_shifted_plan(small, tmp_path, kind):
    """A QP that needs more iterations than allowed (a cold plan towards a far window, one
    iteration allowed) returns QP_BUDGET with the torque of the shifted previous plan, here
    the zero-snap guess at rest: the static torque g(q) (Pinocchio), not a fallback; the plan
    stays valid, so the inner loop keeps running it."""
    robot, sea, _ = small
    mpc = TrackingMPC(robot, sea, MPCOptions(horizon=4, qp_max_iter=1))
    ctrl = MPCController(mpc) if kind == "python" else CompiledMPC.build(mpc, tmp_path, "budget")
    q = np.array([0.3, -0.2])
    g = pin.computeGeneralizedGravity(robot.pinocchio_model, robot.pinocchio_model.createData(),
                                      robot.pinocchio_configuration(q))
    y = np.concatenate([q, q + g / sea.stiffness])
    window = np.tile(q + 2.0, (5, 1))  # the torque limit binds on several stages
    u, st = ctrl.step(y, window)
    assert st == MPCStatus.QP_BUDGET
    np.testing.assert_allclose(u, g, atol=1e-9)
    u_inner = ctrl.torque(y, mpc.inner_period)  # the plan (zero snap) held from rest
    np.testing.assert_allclose(u_inner, g, atol=1e-6)
    # with enough iterations the same QP is solved
    ok = TrackingMPC(robot, sea, MPCOptions(horizon=4))
    assert MPCController(ok).step(y, window)[1] == MPCStatus.OK


def test_qp_work_sizes_match_the_solver(tmp_path):
    from ocp.mpc import dualqp_work_sizes
    from ocp.mpc.dualqp import build_library

    lib = __import__("ctypes").CDLL(str(build_library(tmp_path)))
    for nv, m in ((1, 0), (12, 40), (160, 720)):
        assert dualqp_work_sizes(nv, m) == (lib.dualqp_work_size(nv, m),
                                            lib.dualqp_iwork_size(nv, m))


def test_exact_reference_is_the_taylor_polynomial_of_the_plan():
    """Reference with derivatives and snaps: q(t) inside an interval is the quartic of its left
    sample. Checked on a smooth motion whose fifth derivative bounds the remainder:
    |q - quartic| <= h^5 / 120 max|q^(5)| (the rest-to-rest polynomial, h = 10 ms)."""
    fine = rest_to_rest(np.zeros(2), np.array([0.5, -0.3]), 0.4, samples=10001)
    coarse_t = np.linspace(0.0, 0.4, 41)
    idx = np.searchsorted(fine.t, coarse_t)
    # snap at the left sample of each interval: differences of the fine d3q
    d3 = np.array([np.interp(coarse_t, fine.t, fine.d3q[:, j]) for j in range(2)]).T
    d4 = np.diff(d3, axis=0) / 0.01  # mean snap over each interval
    ref = ocp.mpc.Reference(coarse_t, fine.q[idx], fine.dq[idx], fine.ddq[idx], fine.d3q[idx], d4)
    assert ref.exact
    t = np.linspace(-0.05, 0.45, 777)
    got = ref.sample(t)
    want = fine.sample(t)
    # q^(5) of 126 r^5 - ... scaled by 1/T^5: at most 15120 |dq| / T^5 for this polynomial
    bound = 0.01**5 / 120 * 15120 * 0.5 / 0.4**5 + 0.01**4 / 24 * 0.01 * 15120 * 0.5 / 0.4**5
    # the oracle interpolates the fine samples linearly: error <= h_fine^2 / 8 max|q''|
    interpolation = (fine.t[1] - fine.t[0])**2 / 8 * np.max(np.abs(fine.ddq))
    assert np.max(np.abs(got - want)) < bound + interpolation
    np.testing.assert_allclose(ref.sample([1.0]), fine.q[[-1]], atol=1e-12)  # held at the end


def test_bad_arguments(small):
    robot, sea, mpc = small
    ctrl = MPCController(mpc)
    with pytest.raises(ValueError, match="q_ref"):
        ctrl.step(np.zeros(4), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="measurement"):
        ctrl.step(np.zeros(8), np.zeros((mpc.horizon + 1, 2)))  # (q, dq, theta, dtheta): old
    with pytest.raises(ValueError, match="inner_period"):
        MPCOptions(dt=0.01, inner_period=0.003)
    with pytest.raises(ValueError, match="input_delay"):
        MPCOptions(input_delay=-1)
    with pytest.raises(ValueError, match="horizon"):
        MPCOptions(horizon=1)
    with pytest.raises(ValueError, match="limit_margin"):
        MPCOptions(limit_margin=1.0)
    with pytest.raises(ValueError, match="inner_bandwidth"):
        MPCOptions(inner_bandwidth=-1.0)
    with pytest.raises(ValueError, match="slack_weight"):
        MPCOptions(slack_weight=0.0)


def test_condensed_rows_are_the_derivatives_of_the_constraints(small):
    """Each row of the condensed QP is the derivative of its constraint along the snaps: rolled
    out through the chain in closed form (numpy) and evaluated by the independent flat maps of
    ocp.flat_maps, the torque, motor-velocity, spring-torque, q and q' of every stage move by
    A dz to first order (central differences), and the bounds are the limits minus the values
    at the guess."""
    robot, sea, mpc = small
    n, N, dt = mpc.n, mpc.horizon, mpc.dt
    F = ocp.flat_maps(robot, sea)
    rng = np.random.default_rng(7)
    xhat = np.concatenate([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n),
                           rng.uniform(-5, 5, n), rng.uniform(-50, 50, n)])
    vbar = rng.uniform(-300, 300, (n, N))
    qref = rng.uniform(-0.5, 0.5, (n, N + 1))
    d = rng.uniform(-0.5, 0.5, 2 * n)  # (d_l, d_m)
    _, at, lo, hi = (np.array(ca.DM(a)) for a in mpc.qp_data(xhat, vbar, qref, d))
    lo, hi = lo.ravel(), hi.ravel()
    A = at.T

    def values(dv):
        """Normalised constraint values [u rows | soft rows] along the plan vbar + dv."""
        V = vbar + dv
        x = [xhat[m * n:(m + 1) * n] for m in range(4)]
        torque, soft = [], []
        for k in range(N + 1):
            q, dq, ddq, d3q = x
            v = V[:, min(k, N - 1)]
            theta, dtheta, _, u, tau, *_ = (np.array(a).reshape(-1) for a in
                                            F(q, dq, ddq, d3q, v))
            if k < N:
                torque.append((u + d[:n] + d[n:]) / mpc.u_max)
            if k > 0:
                quantity = {"dtheta": dtheta, "tau": tau + d[:n], "q": q, "dq": dq}
                for name, keep, lo_g, hi_g in mpc.soft_groups:
                    mid, half = 0.5 * (lo_g + hi_g), 0.5 * (hi_g - lo_g)
                    soft.append((quantity[name][keep] - mid) / half)
            if k < N:  # the chain over one sample in closed form
                h = dt
                x = [sum(x[m + i] * h**i / math.factorial(i) for i in range(4 - m))
                     + v * h**(4 - m) / math.factorial(4 - m) for m in range(4)]
        return np.concatenate(torque + soft)

    c0 = values(np.zeros((n, N)))
    m_rows = n * N + mpc.n_soft * N
    np.testing.assert_allclose(-1 - lo[:m_rows], c0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(1 - hi[:m_rows], c0, rtol=0, atol=1e-9)
    for _ in range(3):
        dz = rng.normal(size=mpc.n_var)
        dz[n * N:] = 0.0  # slacks do not enter the constraint values
        dv = mpc._scale_v * dz[:n * N].reshape(N, n).T
        eps = 1e-4
        fd = (values(eps * dv) - values(-eps * dv)) / (2 * eps)
        np.testing.assert_allclose((A @ dz)[:m_rows], fd, rtol=1e-6, atol=1e-7)


def test_closed_loop_sensors_noise_and_quantisation(small, compiled):
    """Noise and quantisation reach the controller, not the plant: the recorded encoder readings
    differ from the simulated angles by about the given deviation and are whole counts; with
    encoder-grade noise (1e-6 rad) on 21-bit encoders the loop keeps every limit and tracks to
    0.5 mrad."""
    robot, sea, mpc = small
    plant = ocp.ElasticJointPlant(robot, sea)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.8, t_start=0.1)
    compiled.reset()
    res = closed_loop(compiled, plant, ref, 1.0, mpc.dt, noise=(1e-6, 1e-6), seed=3)
    states = res.x[::compiled.substeps][: len(res.step_measurement)]  # the plant at the samples
    dev = np.std(res.step_measurement - np.hstack([states[:, :2], states[:, 4:6]]), axis=0)
    np.testing.assert_allclose(dev, 1e-6, rtol=0.3)
    compiled.reset()
    counts = 2**21
    res = closed_loop(compiled, plant, ref, 1.0, mpc.dt, noise=(1e-6, 1e-6), seed=3,
                      encoder_counts=counts)
    steps = res.step_measurement / (2 * np.pi / counts)
    np.testing.assert_allclose(steps, np.round(steps), rtol=0, atol=1e-6)
    rep = limit_report(mpc, plant, res)
    assert np.all(res.status == MPCStatus.OK)
    assert rep["worst_limit_violation"] == 0.0 and rep["tracking_max_rad"] < 5e-4, rep
    with pytest.raises(ValueError, match="noise"):
        closed_loop(compiled, plant, ref, 0.02, mpc.dt, noise=(1e-6, -1.0))


def test_python_and_c_follow_one_contract_on_odd_inputs(small, compiled):
    """A non-finite inner-loop time, a NaN measurement and a NaN reference give the same
    fallback torques and statuses in C and in Python (the fallback written out here: damped
    gravity compensation by Pinocchio with the estimate's disturbances, clipped)."""
    robot, sea, mpc = small
    ctrl = MPCController(mpc)
    compiled.reset()
    q = np.array([0.3, -0.4])
    y = np.concatenate([q, q + 0.01])
    window = np.tile(q, (mpc.horizon + 1, 1))
    for c in (ctrl, compiled):
        u, st = c.step(y, window)
        assert st == MPCStatus.OK
    np.testing.assert_allclose(ctrl.estimate, compiled.estimate, rtol=0, atol=1e-10)
    model = robot.pinocchio_model
    g = pin.computeGeneralizedGravity(model, model.createData(), q)
    for t in (float("nan"), float("inf")):
        u_py, u_c = ctrl.torque(y, t), compiled.torque(y, t)
        est = ctrl.estimate  # this call's estimate, the same in C (checked below)
        np.testing.assert_allclose(compiled.estimate, est, rtol=0, atol=1e-10)
        damped = np.clip(g + est[8:10] + est[10:12] - mpc.fallback_damping * est[6:8],
                         -mpc.u_max, mpc.u_max)
        np.testing.assert_allclose(u_py, damped, rtol=0, atol=1e-9)
        np.testing.assert_allclose(u_c, damped, rtol=0, atol=1e-9)
    bad = window.copy()
    bad[3, 1] = np.nan
    (u_py, st_py), (u_c, st_c) = ctrl.step(y, bad), compiled.step(y, bad)
    assert st_py == st_c == MPCStatus.BAD_REFERENCE
    np.testing.assert_allclose(u_py, u_c, rtol=0, atol=1e-9)


def test_plan_npz_to_reference_to_mpc_round_trip(small, tmp_path):
    """An OCP plan saved by ``Solution.save`` and read by ``load_reference`` is the plan's exact
    piecewise quartic (against ``Solution.evaluate`` between the nodes), and the MPC tracks it
    on the exact plant to 1 mrad with every status OK."""
    robot, sea, mpc = small
    problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [0.4, -0.3], N=12, T=0.5,
                               objective="jerk")
    solution = problem.solve()
    npz, _ = solution.save(tmp_path / "plan")
    ref = ocp.mpc.load_reference(npz, t_start=0.05)
    assert ref.exact and isinstance(ref.trajectory, ocp.QuarticTrajectory)
    assert ref.q is ref.trajectory.q and ref.d4q is ref.trajectory.d4q  # the plan held once
    assert (ref.n, ref.duration) == (2, pytest.approx(solution.T, abs=1e-15))
    t = np.linspace(0.0, solution.T, 301)
    np.testing.assert_allclose(ref.sample(t + 0.05), solution.evaluate(t)["q"], rtol=0,
                               atol=1e-12)
    direct = ocp.mpc.Reference.from_trajectory(solution, t_start=0.05)
    np.testing.assert_allclose(direct.sample(t + 0.05), solution.evaluate(t)["q"], rtol=0,
                               atol=1e-12)
    np.testing.assert_array_equal(direct.t, solution.trajectory.t + 0.05)
    plant = ocp.ElasticJointPlant(robot, sea)
    res = closed_loop(MPCController(mpc), plant, ref, 0.7, mpc.dt)
    rep = limit_report(mpc, plant, res)
    assert np.all(res.status == MPCStatus.OK)
    assert rep["worst_limit_violation"] == 0.0, rep
    assert rep["tracking_max_rad"] < 1e-3, rep


def test_minimum_time_reference_solves_once_and_reads_the_file_back(small, tmp_path, monkeypatch):
    """``minimum_time_reference`` without a file gives the plan's exact reference; with one it
    writes the plan and every later call reads the same reference back (the solve stubbed by
    a small plan, so that only the plumbing is under test)."""
    robot, sea, _ = small
    solution = ocp.PointToPoint(robot, sea, [0.0, 0.0], [0.4, -0.3], N=8, T=0.5,
                                objective="jerk").solve()
    solves = []

    class Plan:
        def ruckig_guess(self):
            return None

        def solve(self, guess):
            solves.append(guess)
            return solution

    monkeypatch.setattr(ocp.mpc.panda, "kinematics_bound_problem", Plan)
    t = np.linspace(0.0, solution.T, 101)
    fresh = ocp.mpc.panda.minimum_time_reference(t_start=0.2, cache=False)
    assert fresh.exact and len(solves) == 1
    np.testing.assert_allclose(fresh.sample(t + 0.2), solution.evaluate(t)["q"], rtol=0, atol=1e-12)
    path = tmp_path / "cache" / "plan.npz"
    written = ocp.mpc.panda.minimum_time_reference(path, t_start=0.2)
    read = ocp.mpc.panda.minimum_time_reference(path, t_start=0.2)
    assert len(solves) == 2 and path.exists()
    times = np.linspace(0.0, 1.0, 333)
    np.testing.assert_array_equal(read.sample(times), written.sample(times))
    np.testing.assert_allclose(read.sample(t + 0.2), solution.evaluate(t)["q"], rtol=0, atol=1e-12)


def test_reference_bad_input():
    """An exact reference names the array of the wrong shape; a plan that holds no trajectory
    is refused by its type; a sampled reference names q."""
    t, q = np.linspace(0.0, 1.0, 5), np.zeros((5, 2))
    with pytest.raises(ValueError, match=r"d4q must have shape \(4, 2\)"):
        ocp.mpc.Reference(t, q, q, q, q, np.zeros((5, 2)))
    with pytest.raises(ValueError, match="strictly increasing"):
        ocp.mpc.Reference(t[::-1], q, q, q, q, np.zeros((4, 2)))
    with pytest.raises(TypeError, match="QuarticTrajectory"):
        ocp.mpc.Reference.from_trajectory(q)
    with pytest.raises(ValueError, match="one row per time sample"):
        ocp.mpc.Reference(t, q[:4])
    sampled = ocp.mpc.Reference(t, q, dq=q)
    assert not sampled.exact and sampled.trajectory is None and sampled.d4q is None
    assert sampled.dq.shape == (5, 2) and (sampled.n, sampled.duration) == (2, 1.0)


def test_mpc_on_a_robot_without_position_or_velocity_limits(small, tmp_path):
    """A robot without position or velocity limits (a modified-DH chain; the small chain with
    its limits removed): the MPC leaves those rows out, no NaN reaches the QP or the C file,
    the C compiles, and C and Python agree in closed loop on the plant."""
    import dataclasses

    dh = pc.RobotModel.from_dh([(0.0, 0.0, 0.0, 0.0), (0.3, 0.0, 0.0, 0.0)],
                               [(1.0, (0.15, 0, 0), np.eye(3) * 1e-2),
                                (0.5, (0.1, 0, 0), np.eye(3) * 5e-3)])
    assert dh.lower is None and dh.velocity_limit is None
    mpc_dh = TrackingMPC(dh, ocp.SEAParameters(2, 300.0, 0.02, torque_limit=[20.0, 10.0]),
                         MPCOptions(horizon=6))
    assert mpc_dh.soft_groups == []
    CompiledMPC.build(mpc_dh, tmp_path, name="dh_mpc")
    import re
    c = (tmp_path / "dh_mpc.c").read_text()
    assert not re.search(r"[={,]\s*-?nan\b", c, re.IGNORECASE)  # no NaN in any constant
    assert "dh_mpc_q_lower[2] = {-INFINITY, -INFINITY}" in c

    robot, sea, _ = small
    free = dataclasses.replace(robot, lower=None, upper=None, velocity_limit=None)
    sea = ocp.SEAParameters(2, 500.0, 0.05, torque_limit=robot.effort_limit)
    mpc = TrackingMPC(free, sea, MPCOptions(horizon=6))
    compiled = CompiledMPC.build(mpc, tmp_path / "free", name="free_mpc")
    ref = rest_to_rest(np.zeros(2), np.array([0.3, -0.2]), 0.5, t_start=0.05)
    plant = ocp.ElasticJointPlant(free, sea, robot.pinocchio_model)
    res = closed_loop(compiled, plant, ref, 0.4, mpc.dt, shadow=MPCController(mpc))
    assert np.all(res.status == MPCStatus.OK)
    assert res.shadow_status_equal and res.shadow_max_du < 1e-8


def test_compiled_mpc_raises_when_init_fails(small, tmp_path):
    """``<name>_init`` refuses work memory smaller than the QP solver needs; CompiledMPC says so
    instead of running on a broken memory (the work size is shrunk in the exported C)."""
    from ocp.mpc import compile_mpc, export_mpc

    _, _, mpc = small
    paths = export_mpc(mpc, tmp_path, name="tiny")
    w, _ = ocp.mpc.dualqp_work_sizes(mpc.n_var, mpc.n_con)
    c = paths.source.read_text()
    assert f"> {w} ||" in c
    paths.source.write_text(c.replace(f"> {w} ||", f"> {w - 1} ||"))
    with pytest.raises(RuntimeError, match="tiny_init failed"):
        CompiledMPC(compile_mpc(paths.source), "tiny")


def test_estimator_converges_and_estimates_the_payload_torque(small):
    """The extended Kalman filter in closed loop on a plant with an unmodelled 0.5 kg payload,
    21-bit encoders with 1e-6 rad noise: its velocities follow the plant's, and its link-side
    model error ``d_l - kappa K (theta - q)`` (the torque the payload adds) matches Pinocchio's
    ``rnea(with payload) - rnea(without)`` at the plant's true state and acceleration: after
    0.1 s its RMS error on each joint is below 5 % of the payload's largest torque (0.33 Nm;
    the largest single error is larger, ~17 %: noise and the lag of the random walk)."""
    robot, sea, mpc = small
    heavy = pc.Payload(0.5, (0.0, 0.0, 0.05)).attach_pinocchio(robot.pinocchio_model)
    plant = ocp.ElasticJointPlant(robot, sea, heavy)
    log = []

    class Recording(MPCController):
        def step(self, y, window):
            out = super().step(y, window)
            log.append(self.estimate)
            return out

        def torque(self, y, t):
            out = super().torque(y, t)
            log.append(self.estimate)
            return out

    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.8, t_start=0.1)
    res = closed_loop(Recording(mpc), plant, ref, 1.2, mpc.dt, noise=(1e-6, 1e-6), seed=2,
                      encoder_counts=2**21)
    E, X, n = np.array(log), res.x[:-1], 2
    m0, m1 = robot.pinocchio_model, heavy
    d0, d1 = m0.createData(), m1.createData()
    payload = []
    for x, u in zip(X, res.u[:-1]):
        a = plant.rhs(x, u)[n:2 * n]
        qq = robot.pinocchio_configuration(x[:n])
        payload.append(pin.rnea(m1, d1, qq, x[n:2 * n], a) - pin.rnea(m0, d0, qq, x[n:2 * n], a))
    payload = np.array(payload)
    d_link = E[:, 4 * n:5 * n] - E[:, 6 * n:] * sea.stiffness * (E[:, 2 * n:3 * n] - E[:, :n])
    late = res.t[:-1] >= 0.1
    err = d_link[late] - payload[late]
    assert np.all(np.sqrt(np.mean(err**2, axis=0)) <= 0.05 * np.max(np.abs(payload)))
    assert np.max(np.abs(E[late, n:2 * n] - X[late, n:2 * n])) < 0.02  # rad/s, of 0.9 peak
    assert limit_report(mpc, plant, res)["worst_limit_violation"] == 0.0


def test_delay_compensation(small):
    """A plant whose torque acts 3 inner periods (3 ms) late: with the delay known to the
    controller (input_delay=3) it tracks as without delay (within 20 % of the delay-free run's
    largest error, every limit kept); with the delay unknown the error is larger."""
    robot, sea, _ = small
    plant = ocp.ElasticJointPlant(robot, sea)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.8, t_start=0.1)

    def run(known, acting):
        mpc = TrackingMPC(robot, sea, MPCOptions(horizon=8, input_delay=known))
        res = closed_loop(MPCController(mpc), plant, ref, 1.0, mpc.dt, delay=acting)
        return limit_report(mpc, plant, res), res
    base, _ = run(0, 0)
    known, res = run(3, 3)
    unknown, _ = run(0, 3)
    assert known["worst_limit_violation"] == 0.0 and np.all(res.status == MPCStatus.OK)
    assert known["tracking_max_rad"] <= 1.2 * base["tracking_max_rad"], (known, base)
    assert unknown["tracking_max_rad"] > 1.5 * known["tracking_max_rad"], (unknown, known)


def test_c_and_python_agree_under_noise_and_delay(small, tmp_path):
    """The compiled controller and its Python twin on the same noisy, quantised encoder
    readings with a 1 ms input delay: the same statuses and the same torques to 1e-8 Nm."""
    robot, sea, _ = small
    mpc = TrackingMPC(robot, sea, MPCOptions(horizon=8, input_delay=1))
    ctrl = CompiledMPC.build(mpc, tmp_path, name="delay_mpc")
    assert (ctrl.substeps, ctrl.delay) == (mpc.substeps, 1)
    heavy = pc.Payload(0.5, (0.0, 0.0, 0.05)).attach_pinocchio(robot.pinocchio_model)
    plant = ocp.ElasticJointPlant(robot, sea, heavy)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.6, t_start=0.05)
    res = closed_loop(ctrl, plant, ref, 0.4, mpc.dt, shadow=MPCController(mpc),
                      noise=(1e-5, 1e-5), seed=4, encoder_counts=2**21, delay=1)
    assert res.shadow_status_equal
    assert res.shadow_max_du < 1e-8, res.shadow_max_du


def test_row_shift_maps_each_row_to_the_same_constraint_one_stage_later(small):
    """The guess of the next sample is this one's plan shifted: from xhat_1 = A xhat + B v_0 (the
    exact chain) with vbar shifted, the rows of stage k are this QP's rows of stage k + 1, so
    their bounds (the constraint values at the guess) are equal where row_shift maps them."""
    _, _, mpc = small
    n, N = mpc.n, mpc.horizon
    rng = np.random.default_rng(3)
    xhat = np.concatenate([rng.uniform(-0.5, 0.5, n), rng.uniform(-1, 1, n),
                           rng.uniform(-3, 3, n), rng.uniform(-20, 20, n)])
    vbar = rng.uniform(-100, 100, (n, N))
    qref = rng.uniform(-0.5, 0.5, (n, N + 1))
    d = rng.uniform(-0.5, 0.5, 2 * n)
    A, B = ocp.mpc.chain_matrices(n, mpc.dt)
    _, _, lo0, hi0 = (np.array(v).ravel() for v in mpc.qp_data(xhat, vbar, qref, d))
    x1, v1 = A @ xhat + B @ vbar[:, 0], np.hstack([vbar[:, 1:], vbar[:, -1:]])
    _, _, lo1, hi1 = (np.array(v).ravel() for v in mpc.qp_data(x1, v1, qref, d))
    shift = mpc.row_shift
    assert shift.shape == (mpc.n_con,)
    mapped = shift >= 0
    assert np.sum(~mapped) == n + mpc.n_soft + 1  # the last stage's torque, soft, slack rows
    np.testing.assert_allclose(lo1[mapped], lo0[shift[mapped]], rtol=0, atol=1e-9)
    np.testing.assert_allclose(hi1[mapped], hi0[shift[mapped]], rtol=0, atol=1e-9)
    # and it is not the identity: without the shift the bounds differ
    assert np.abs(lo1[:n * (N - 1)] - lo0[:n * (N - 1)]).max() > 1e-6


def test_warm_start_leaves_the_closed_loop_unchanged(small, velocity_limited, tmp_path):
    """The compiled controller with and without the warm start, in the closed loop of the
    velocity-limited chain (active rows at many steps): the same torques to 1e-9, the same
    statuses; the warm start changes the iteration counts (report in docs/embedded-mpc.md)."""
    robot, _, _ = small
    sea, mpc, warm = velocity_limited
    cold_mpc = TrackingMPC(robot, sea, MPCOptions(horizon=8, qp_warm_start=False))
    cold = CompiledMPC.build(cold_mpc, tmp_path, name="cold_mpc")
    plant = ocp.ElasticJointPlant(robot, sea)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.8, t_start=0.1)
    runs = {}
    for name, ctrl in (("warm", warm), ("cold", cold)):
        ctrl.reset()
        res = closed_loop(ctrl, plant, ref, 1.2, mpc.dt)
        runs[name] = res, np.asarray(res.qp_iterations)
    (rw, it_w), (rc, it_c) = runs["warm"], runs["cold"]
    np.testing.assert_array_equal(rw.status, rc.status)
    np.testing.assert_allclose(rw.step_u, rc.step_u, rtol=0, atol=1e-9)
    assert np.count_nonzero(it_c) > 10 and np.any(it_w != it_c), (it_w, it_c)


def test_step_time_budget_on_the_users_clock(small, tmp_path):
    """A clock that advances one 'second' per call and a budget of 3.5 s: the step starts at 1,
    the checks before QP iterations 1..4 read 2..5, so the fourth stops it after 3 iterations
    (dualqp flag 4) and the step applies the shifted previous plan, the static torque g(q)
    (Pinocchio) at rest, as for the iteration budget. Without a clock there is no time budget."""
    robot, sea, _ = small
    mpc = TrackingMPC(robot, sea, MPCOptions(horizon=4, step_budget_seconds=3.5))
    ctrl = CompiledMPC.build(mpc, tmp_path, "timed")
    q = np.array([0.3, -0.2])
    g = pin.computeGeneralizedGravity(robot.pinocchio_model, robot.pinocchio_model.createData(),
                                      robot.pinocchio_configuration(q))
    y = np.concatenate([q, q + g / sea.stiffness])
    window = np.tile(q + 2.0, (5, 1))
    u, st = ctrl.step(y, window)  # no clock given: solved
    assert st == MPCStatus.OK and ctrl.qp_flag == 0 and ctrl.qp_iterations > 3
    calls = []

    def clock():
        calls.append(1)
        return float(len(calls))

    ctrl.set_clock(clock)
    ctrl.reset()  # the clock stays set
    u, st = ctrl.step(y, window)
    assert st == MPCStatus.QP_BUDGET and ctrl.qp_flag == 4
    assert ctrl.qp_iterations == 3 and len(calls) == 5
    np.testing.assert_allclose(u, g, atol=1e-9)
    ctrl.set_clock(None)
    ctrl.reset()
    assert ctrl.step(y, window)[1] == MPCStatus.OK
    with pytest.raises(ValueError, match="step_budget_seconds"):
        MPCOptions(step_budget_seconds=0.0)


# -- the payload as a run-time input (MPCOptions(payload_input=True)) -----------------------------

@pytest.fixture(scope="module")
def payload_mpc(small):
    """The small chain's MPC with the payload input, and a physical payload with an offset centre
    of mass and a full inertia on the last link's body frame."""
    robot, sea, _ = small
    rng = np.random.default_rng(7)
    A = rng.normal(size=(3, 3))
    payload = pc.parameters.payload_parameters(0.8, (0.03, -0.02, 0.06), 1e-3 * (A @ A.T + np.eye(3)))
    return TrackingMPC(robot, sea, MPCOptions(horizon=8, payload_input=True)), payload


def _random_arguments(f: ca.Function, rng) -> list:
    """Random inputs of every input of ``f`` but its payload (the last input when it has one)."""
    names = [f.name_in(i) for i in range(f.n_in()) if f.name_in(i) != "payload"]
    return [rng.uniform(-1, 1, f.size_in(name)) for name in names]


def _mpc_functions(mpc) -> dict:
    e = mpc.estimator
    return {f.name(): f for f in (mpc.flat_state, mpc.stage, mpc.terminal, mpc.qp_data,
                                  mpc.update, mpc.torque, mpc.fallback, e.init, e.filter,
                                  e.propagate, e.predict)}


def _outputs(f: ca.Function, args: list) -> list:
    out = f.call(args)
    return [np.array(ca.DM(o)) for o in out]


def _scale(b: np.ndarray) -> float:
    """The largest finite magnitude of ``b``, at least 1 (the QP's bounds hold infinities)."""
    finite = np.abs(b[np.isfinite(b)])
    return max(1.0, float(np.max(finite))) if finite.size else 1.0


def test_payload_input_at_zero_is_the_folded_model(small, payload_mpc):
    """Every Function of the MPC with the payload input, at payload 0, equals the one with the
    robot's inertias folded, at random inputs (to 1e-12 relative); every one that uses the
    dynamics has the input (the default-off C is byte for byte the C without it: the export
    leaves out every payload line)."""
    _, _, folded = small
    mpc, _ = payload_mpc
    rng = np.random.default_rng(3)
    with_input, without = _mpc_functions(mpc), _mpc_functions(folded)
    for name, f in with_input.items():
        g = without[name]
        assert f.n_in() == g.n_in() + 1 and f.name_in(f.n_in() - 1) == "payload", name
        args = _random_arguments(g, rng)
        for a, b in zip(_outputs(f, [*args, np.zeros(10)]), _outputs(g, args)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * _scale(b),
                                       err_msg=name)
    assert mpc.estimator.model.n_in() == 1  # the estimate's model has no dynamics


def test_payload_input_equals_the_model_with_the_payload_added(small, payload_mpc):
    """With a payload set, every Function equals that of the MPC of the robot with the payload
    rigidly added to its last link (pga_casadi.Payload.attach, constants folded), to
    1e-9 relative; and independently of our dynamics: the flat state's q'' is Pinocchio's ABA
    under the spring torque and the fallback torque Pinocchio's gravity, both on the Pinocchio
    model with the payload appended (pga_casadi.Payload.attach_pinocchio)."""
    robot, sea, _ = small
    mpc, payload = payload_mpc
    heavy = TrackingMPC(pc.Payload.from_parameters(payload).attach(robot), sea, MPCOptions(horizon=8))
    rng = np.random.default_rng(5)
    with_input, added = _mpc_functions(mpc), _mpc_functions(heavy)
    for name, f in with_input.items():
        args = _random_arguments(added[name], rng)
        for a, b in zip(_outputs(f, [*args, payload]), _outputs(added[name], args)):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * _scale(b),
                                       err_msg=name)
    model = pc.Payload.from_parameters(payload).attach_pinocchio(robot.pinocchio_model)
    data = model.createData()
    n = robot.n
    for _ in range(5):
        q, dq, theta, dtheta = (rng.uniform(-1, 1, n) for _ in range(4))
        d = rng.uniform(-1, 1, n)
        x = np.array(mpc.flat_state(q, dq, theta, dtheta, d, payload)).reshape(-1)
        qq = robot.pinocchio_configuration(q)
        ddq = pin.aba(model, data, qq, dq, sea.stiffness * (theta - q) - d)
        np.testing.assert_allclose(x[2 * n:3 * n], ddq, rtol=0, atol=1e-9)
        u = np.array(mpc.fallback(q, np.zeros(n), np.zeros(2 * n), payload)).reshape(-1)
        g = pin.computeGeneralizedGravity(model, data, qq)
        np.testing.assert_allclose(u, np.clip(g, -mpc.u_max, mpc.u_max), rtol=0, atol=1e-9)
        assert np.max(np.abs(g - pin.computeGeneralizedGravity(
            robot.pinocchio_model, robot.pinocchio_model.createData(), qq))) > 1e-3  # it matters


def test_c_and_python_agree_with_a_payload(small, payload_mpc, tmp_path):
    """The compiled controller with the payload input and its Python twin, the payload set in
    both, on a plant carrying that payload with noisy, quantised encoders and a 1 ms delay: the
    same statuses and torques to 1e-8 Nm. With the payload known the exact-model closed loop
    keeps every limit and tracks as the nominal one does (max error below 0.5 mrad)."""
    robot, sea, _ = small
    _, payload = payload_mpc
    mpc = TrackingMPC(robot, sea, MPCOptions(horizon=8, input_delay=1, payload_input=True))
    ctrl = CompiledMPC.build(mpc, tmp_path, name="payload_mpc")
    assert ctrl.payload_input
    shadow = MPCController(mpc)
    ctrl.set_payload(payload)
    shadow.set_payload(payload)
    np.testing.assert_array_equal(shadow.payload, payload)
    # the C setter itself refuses a negative mass and a NaN, and keeps the payload in use (the
    # closed loop below agrees with the shadow's payload)
    dbl = ctypes.POINTER(ctypes.c_double)
    for bad in ([-1.0] + [0.0] * 9, [1.0, np.nan] + [0.0] * 8):
        assert ctrl._set_payload(ctrl._mem, np.array(bad).ctypes.data_as(dbl)) == -1
    heavy = pc.Payload.from_parameters(payload).attach_pinocchio(robot.pinocchio_model)
    plant = ocp.ElasticJointPlant(robot, sea, heavy)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.6, t_start=0.05)
    res = closed_loop(ctrl, plant, ref, 0.4, mpc.dt, shadow=shadow, noise=(1e-5, 1e-5), seed=4,
                      encoder_counts=2**21, delay=1)
    assert res.shadow_status_equal
    assert res.shadow_max_du < 1e-8, res.shadow_max_du
    # reset: the payload is 0 again in both (C: <name>_init), and they still agree
    ctrl.reset()
    shadow.reset()
    np.testing.assert_array_equal(shadow.payload, np.zeros(10))
    res = closed_loop(ctrl, plant, ref, 0.2, mpc.dt, shadow=shadow, delay=1)
    assert res.shadow_max_du < 1e-8, res.shadow_max_du
    # the known payload on the exact plant: as the nominal closed loop
    known = MPCController(TrackingMPC(robot, sea, MPCOptions(horizon=8, payload_input=True)))
    known.set_payload(payload)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.8, t_start=0.1)
    res = closed_loop(known, plant, ref, 1.0, mpc.dt)
    rep = limit_report(known.mpc, plant, res)
    assert rep["worst_limit_violation"] == 0.0, rep
    assert rep["tracking_max_rad"] < 5e-4, rep


def test_bad_payload(small, payload_mpc, compiled):
    """A payload of the wrong size, a negative mass or an unphysical inertia, a payload for an
    MPC without the input, a frame the robot lacks: ValueError naming it. The C setter refuses
    a negative mass or a non-finite entry (test_c_and_python_agree_with_a_payload)."""
    robot, sea, folded = small
    mpc, payload = payload_mpc
    ctrl = MPCController(mpc)
    with pytest.raises(ValueError, match="payload must have 10 entries"):
        ctrl.set_payload(np.zeros(9))
    with pytest.raises(ValueError, match="mass must be non-negative"):
        ctrl.set_payload([-1.0] + [0.0] * 9)
    with pytest.raises(ValueError, match="positive semidefinite|triangle"):
        ctrl.set_payload([1.0, 0, 0, 0, -1.0, 0, 1.0, 0, 0, 1.0])
    with pytest.raises(ValueError, match="finite"):
        ctrl.set_payload([1.0, np.nan] + [0.0] * 8)
    np.testing.assert_array_equal(ctrl.payload, np.zeros(10))  # unchanged by the refusals
    with pytest.raises(ValueError, match="payload_input=True"):
        MPCController(folded).set_payload(payload)
    with pytest.raises(ValueError, match="payload_input=True"):
        compiled.set_payload(payload)
    assert not compiled.payload_input and MPCController(folded).payload is None
    with pytest.raises(ValueError, match="needs payload_input=True"):
        MPCOptions(payload_frame="tool")
    with pytest.raises(TypeError, match="payload_input"):
        MPCOptions(payload_input="yes")
    with pytest.raises(ValueError, match="'tool' is not a frame"):
        TrackingMPC(robot, sea, MPCOptions(horizon=8, payload_input=True, payload_frame="tool"))


# -- encoders as they are: link and motor noise, and an independent closed loop -------------------

def _rk4_loop(ctrl, pin_model, K, B, limits, ref, t_final, link_noise, motor_noise, link_bits,
              motor_bits, delay, seed, h_plant=25e-6, stop_at_fallback=False):
    """The closed loop with its own plant, written here: Pinocchio's ABA on the link side, the
    motor and spring equations, a fixed-step RK4 of 25 us, every limit checked at every RK4
    step; encoders with white noise quantised to whole counts; the torque acts ``delay``
    periods late. Returns the statuses, the worst use of each limit and whether every torque was
    finite (``stop_at_fallback``: up to the first step that is not OK)."""
    n = pin_model.nv
    data = pin_model.createData()

    def rhs(x, u):
        q, dq, th, dth = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
        spring = K * (th - q)
        return np.concatenate([dq, pin.aba(pin_model, data, q, dq, spring), dth, (u - spring) / B])

    q0 = ref.q[0]
    x = np.concatenate([q0, 0 * q0, q0 + pin.computeGeneralizedGravity(pin_model, data, q0) / K,
                        0 * q0])
    rng = np.random.default_rng(seed)
    std = np.repeat([link_noise, motor_noise], n)
    quantum = np.repeat([2 * np.pi / 2**link_bits, 2 * np.pi / 2**motor_bits], n)
    h = ctrl.dt / ctrl.substeps
    pipe = [K * (x[2 * n:3 * n] - x[:n])] * delay
    use = {name: 0.0 for name in limits}
    statuses, finite = [], True
    for k in range(int(round(t_final / ctrl.dt))):
        window = ref.window(k * ctrl.dt + delay * h, ctrl.horizon, ctrl.dt)
        for j in range(ctrl.substeps):
            y = np.concatenate([x[:n], x[2 * n:3 * n]]) + std * rng.standard_normal(2 * n)
            y = np.round(y / quantum) * quantum
            if j == 0:
                u, status = ctrl.step(y, window)
                statuses.append(int(status))
                if stop_at_fallback and status != MPCStatus.OK:
                    return np.array(statuses), use, finite
            else:
                u = ctrl.torque(y, j * h)
            finite &= bool(np.all(np.isfinite(u)))
            pipe.append(np.asarray(u, dtype=float))
            ua = pipe.pop(0)
            use["u"] = max(use["u"], float(np.max(np.abs(ua) / limits["u"])))
            for _ in range(int(round(h / h_plant))):
                k1 = rhs(x, ua)
                k2 = rhs(x + 0.5 * h_plant * k1, ua)
                k3 = rhs(x + 0.5 * h_plant * k2, ua)
                k4 = rhs(x + h_plant * k3, ua)
                x = x + h_plant / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                use["dtheta"] = max(use["dtheta"], float(np.max(np.abs(x[3 * n:]) / limits["dtheta"])))
                use["dq"] = max(use["dq"], float(np.max(np.abs(x[n:2 * n]) / limits["dq"])))
                use["spring"] = max(use["spring"], float(np.max(
                    np.abs(K * (x[2 * n:3 * n] - x[:n])) / limits["spring"])))
    return np.array(statuses), use, finite


def test_panda_with_link_encoder_noise_independent_loop():
    """The Panda's MPC (ocp.mpc.panda settings, Python twin of the C controller) for 0.3 s of a
    fast rest-to-rest motion in the loop above: link noise 1e-4 rad on a 19-bit link encoder,
    1e-6 rad on a 21-bit motor encoder, a known 1 ms delay. Every step OK, every limit kept,
    every torque finite. The filter that weighs both encoders alike (the tuning of a single
    position noise of 1e-5 rad) differentiates the link noise into the plan: the same loop falls
    back (QP_BUDGET) or breaks a limit."""
    from ocp import panda
    from ocp.mpc.panda import PANDA_MPC_OPTIONS, panda_tracking_mpc

    sea = panda.stiff_sea()
    limits = {"u": panda.TAU_MAX, "dtheta": panda.DQ_MAX, "dq": panda.DQ_MAX,
              "spring": sea.stiffness * panda.DEFLECTION_MAX}
    ref = rest_to_rest(panda.Q_START, panda.Q_GOAL, 1.6, t_start=0.05)
    model = panda.panda_robot().pinocchio_model
    results = {}
    for name, est in (("panda", PANDA_MPC_OPTIONS["estimator"]),
                      ("alike", ocp.mpc.EstimatorOptions(
                          link_noise=1e-5, motor_noise=1e-5, acceleration_noise=0.01,
                          link_disturbance_rate=0.5, motor_disturbance_rate=2.0,
                          stiffness_rate=0.001))):
        mpc = panda_tracking_mpc(input_delay=1, estimator=est)
        results[name] = _rk4_loop(MPCController(mpc), model, sea.stiffness, sea.motor_inertia,
                                  limits, ref, 0.3, 1e-4, 1e-6, 19, 21, 1, seed=3,
                                  stop_at_fallback=name == "alike")
    statuses, use, finite = results["panda"]
    assert finite and np.all(statuses == MPCStatus.OK), statuses
    assert max(use.values()) <= 1.0, use
    statuses, use, _ = results["alike"]
    assert np.any(statuses != MPCStatus.OK) or max(use.values()) > 1.0, (statuses, use)


def test_encoder_noise_from_a_stationary_recording():
    """White noise of known standard deviations on a slowly drifting arm, quantised to 2^21
    counts: the estimate is within 5 % of the noise (with the quantisation's 1/sqrt(12) count
    added in quadrature), per encoder."""
    rng = np.random.default_rng(0)
    T, n = 4000, 3
    link, motor = np.array([1e-4, 3e-5, 2e-5]), np.array([1e-6, 2e-6, 5e-6])
    drift = 1e-3 * np.sin(np.linspace(0, 1, T))[:, None]
    q = 0.3 + drift + link * rng.standard_normal((T, n))
    theta = 0.31 + drift + motor * rng.standard_normal((T, n))
    quantum = 2 * np.pi / 2**21
    y = np.round(np.hstack([q, theta]) / quantum) * quantum
    est_link, est_motor = ocp.mpc.encoder_noise(y, n)
    expected = np.sqrt(np.concatenate([link, motor])**2 + quantum**2 / 12)
    np.testing.assert_allclose(np.concatenate([est_link, est_motor]), expected, rtol=0.05)
    with pytest.raises(ValueError, match="recording"):
        ocp.mpc.encoder_noise(y[:, :5], n)
    with pytest.raises(ValueError, match="NaN"):
        ocp.mpc.encoder_noise(np.where(y > 0.3, np.nan, y), n)


def test_stiffness_error_only_where_selected_and_bounded(small):
    """kappa of a joint left out of stiffness_joints stays exactly 0 under any measurement;
    where it is estimated, a measurement that pulls it far stops at the limit. Bad options name
    themselves."""
    robot, sea, _ = small
    est = ocp.mpc.EstimatorOptions(stiffness_joints=[True, False], stiffness_limit=0.25,
                                   stiffness_rate=1e3, initial_stiffness=1.0)
    mpc = TrackingMPC(robot, sea, MPCOptions(horizon=4, estimator=est))
    ctrl = MPCController(mpc)
    rng = np.random.default_rng(1)
    q = np.array([0.3, -0.2])
    for _ in range(200):  # motor encoders far from what the spring torque allows
        y = np.concatenate([q, q + 0.3 * rng.standard_normal(2)])
        ctrl.torque(y, 0.001)
        kappa = ctrl.estimate[12:14]
        assert kappa[1] == 0.0 and abs(kappa[0]) <= 0.25
    assert abs(kappa[0]) == pytest.approx(0.25)  # it was pulled to the bound
    for bad in (dict(link_noise=-1e-5), dict(motor_noise=[1e-6, np.nan]), dict(stiffness_limit=1.0),
                dict(stiffness_time_constant=0.0)):
        name = next(iter(bad))
        with pytest.raises(ValueError, match=name):
            ocp.mpc.EstimatorOptions(**bad)
    with pytest.raises(ValueError, match="stiffness_joints"):
        TrackingMPC(robot, sea, MPCOptions(horizon=4, estimator=ocp.mpc.EstimatorOptions(
            stiffness_joints=[True])))


def test_closed_loop_refuses_another_sample_time(small, compiled):
    robot, sea, mpc = small
    plant = ocp.ElasticJointPlant(robot, sea)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.6)
    for ctrl in (MPCController(mpc), compiled):
        with pytest.raises(ValueError, match="dt = 0.02"):
            closed_loop(ctrl, plant, ref, 0.1, 0.02)


def test_move_blocking_is_the_per_sample_qp_restricted_to_blocks(small):
    """With move_blocks the QP is the per-sample QP in the variables z = E z_b (each block's
    snap deviation repeated over its samples, slacks 1:1): the same bounds, rows A E, gradient
    E' g and Hessian E' H E; and the update applies E z_b."""
    robot, sea, mpc = small
    n, N = mpc.n, mpc.horizon
    blocks = (1, 2, 5)
    blocked = TrackingMPC(robot, sea, MPCOptions(horizon=N, move_blocks=blocks))
    E = np.zeros((mpc.n_var, n * len(blocks) + N))
    start = 0
    for b, length in enumerate(blocks):
        for k in range(start, start + length):
            E[k * n:(k + 1) * n, b * n:(b + 1) * n] = np.eye(n)
        start += length
    E[n * N:, n * len(blocks):] = np.eye(N)
    assert blocked.n_var == E.shape[1] and blocked.n_con == mpc.n_con
    rng = np.random.default_rng(3)
    args = (np.concatenate([rng.uniform(-1, 1, 2 * n), rng.uniform(-5, 5, n), rng.uniform(-50, 50, n)]),
            rng.uniform(-300, 300, (n, N)), rng.uniform(-0.5, 0.5, (n, N + 1)), rng.uniform(-0.5, 0.5, 2 * n))
    g, at, lo, hi = (np.array(ca.DM(a)) for a in mpc.qp_data(*args))
    gb, atb, lob, hib = (np.array(ca.DM(a)) for a in blocked.qp_data(*args))
    np.testing.assert_allclose(lob, lo, rtol=0, atol=1e-12)
    np.testing.assert_allclose(hib, hi, rtol=0, atol=1e-12)
    np.testing.assert_allclose(atb.T, at.T @ E, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(gb.ravel(), E.T @ g.ravel(), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(blocked.hessian, E.T @ mpc.hessian @ E, rtol=1e-12, atol=1e-9)
    dzb = rng.normal(size=blocked.n_var)
    for a, b in zip(blocked.update(args[0], args[1], dzb, args[3]),
                    mpc.update(args[0], args[1], E @ dzb, args[3])):
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-9)
    with pytest.raises(ValueError, match="move_blocks"):
        MPCOptions(horizon=N, move_blocks=(1, 2))


def test_innovation_monitor_reports_beyond_the_envelope(small, compiled):
    """The innovation monitor is the moving mean of each encoder's squared innovation over its
    predicted variance: C and Python agree on it; ten times the encoder noise raises it about
    a hundredfold (the innovations are the noise); above ``envelope_limit`` the steps say
    BEYOND_ENVELOPE while the torque stays the MPC's (finite, the plan kept, no limit
    exceeded), below it they are OK."""
    robot, sea, mpc = small
    plant = ocp.ElasticJointPlant(robot, sea)
    ref = rest_to_rest(np.zeros(2), 0.5 * np.ones(2), 0.8, t_start=0.1)
    compiled.reset()
    shadow = MPCController(mpc)
    res = closed_loop(compiled, plant, ref, 0.6, mpc.dt, noise=(1e-5, 1e-5), seed=5, shadow=shadow)
    assert np.all(res.status == MPCStatus.OK), res.status
    nominal = compiled.monitor
    assert np.all(nominal > 0)
    np.testing.assert_allclose(nominal, shadow.monitor, rtol=1e-6)
    limit = 20 * float(nominal.max())
    watched = TrackingMPC(robot, sea, MPCOptions(horizon=mpc.horizon, envelope_limit=(limit, limit)))
    for noise, beyond in ((1e-5, False), (1e-4, True)):
        ctrl = MPCController(watched)
        res = closed_loop(ctrl, plant, ref, 0.6, mpc.dt, noise=(noise, noise), seed=5)
        assert set(np.unique(res.status)) <= {MPCStatus.OK, MPCStatus.BEYOND_ENVELOPE}
        assert np.any(res.status == MPCStatus.BEYOND_ENVELOPE) == beyond, res.status
        assert np.all(np.isfinite(res.step_u))
        assert limit_report(watched, plant, res)["worst_limit_violation"] == 0.0
        if beyond:
            assert np.all(ctrl.monitor > 50 * nominal), ctrl.monitor / nominal
            assert res.status[-1] == MPCStatus.BEYOND_ENVELOPE
    with pytest.raises(ValueError, match="envelope_limit"):
        MPCOptions(envelope_limit=(1.0, -1.0))


def test_payload_as_a_payload_object(small, payload_mpc):
    """set_payload takes a pga_casadi.Payload as well as its 10 parameters: the same model
    input; a Payload on another frame than the MPC's is refused, naming both."""
    robot, _, _ = small
    mpc, parameters = payload_mpc
    body = pc.Payload.from_parameters(parameters)
    ctrl = MPCController(mpc)
    ctrl.set_payload(body)
    np.testing.assert_allclose(ctrl.payload, parameters, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="frame"):
        ctrl.set_payload(pc.Payload(1.0, frame=robot.joint_names[0]))


def test_limit_report_leaves_out_unlimited_joints():
    """An infinite bound is no limit (the one encoding of ocp.limits): a joint without one does
    not enter the worst use, however far it moves, and a limit absent on every joint is left
    out of the report; the bounded joints' use is max |value| / bound, by hand."""
    from types import SimpleNamespace

    inf = np.inf
    robot = SimpleNamespace(lower=np.array([-1.0, -inf]), upper=np.array([1.0, inf]),
                            velocity_limit=np.array([2.0, inf]))
    sea = SimpleNamespace(motor_velocity_limit=np.array([inf, inf]), spring_torque_limit=None,
                          deflection_limit=np.array([0.1, 0.1]), stiffness=np.array([100.0, 100.0]))
    mpc = SimpleNamespace(robot=robot, sea=sea, u_max=np.array([10.0, inf]))
    q = np.array([[0.0, 0.0], [0.5, 100.0], [-0.25, -300.0]])
    dq = np.array([[0.0, 0.0], [1.0, 50.0], [-0.5, 9.0]])
    theta = q + np.array([[0.0, 0.0], [0.02, 0.05], [-0.01, 0.0]])
    result = SimpleNamespace(q=q, dq=dq, theta=theta, dtheta=np.zeros_like(q),
                             u=np.array([[1.0, 1e6], [-5.0, 0.0], [0.0, 0.0], [0.0, 0.0]]),
                             q_ref=np.zeros_like(q))
    report = limit_report(mpc, SimpleNamespace(sea=sea), result)
    assert set(report["limits"]) == {"u", "deflection", "q", "dq"}  # no motor-velocity limit
    np.testing.assert_allclose([report["limits"][k] for k in ("u", "deflection", "q", "dq")],
                               [0.5, 0.5, 0.5, 0.5], rtol=1e-12)
    assert report["worst_limit_violation"] == 0.0
