"""Inverse dynamics and its time derivatives against independent references.

* tau: ``pin.rnea``; tau': the chain rule of ``pin.computeRNEADerivatives``;
* tau'' ... tau^(4): CasADi forward AD (``jtimes``) of the plain 3-vector RNEA of
  ``pga_casadi.baselines.rnea`` (no PGA code in it), and a central finite difference of
  Pinocchio's tau' along a polynomial trajectory;
* tau^(5) ... tau^(9): CasADi AD in time of the same RNEA along a polynomial trajectory;
* armature and custom gravity: ``pin.rnea`` with the same ``model.armature`` / ``model.gravity``;
* forward kinematics: Pinocchio's placements, spatial velocities and accelerations.
"""

from math import factorial

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import pga_casadi as pc
from pga_casadi.baselines.rnea import ad_inverse_dynamics
from pga_casadi.testing.chains import random_chain

ARMS = ["panda", "ur5", "kinova", "z1", "xarm7", "bravo7_no_ee", "talos_arm"]
CHAINS = {"chain_prismatic_8": (8, 3), "chain_prismatic_5": (5, 2)}  # (n, prismatic_every)
ROBOTS = ARMS + list(CHAINS)
FORMULATIONS = ["local", "paper"]
N_STATES = 100
TOL = 1e-9


def load(name: str) -> pc.RobotModel:
    if name in CHAINS:
        n, every = CHAINS[name]
        return pc.RobotModel.from_pinocchio(random_chain(n, seed=n, prismatic_every=every), name=name)
    return pc.RobotModel.from_example_robot_data(name)


_cache = {}


def robot_of(name: str) -> pc.RobotModel:
    if name not in _cache:
        _cache[name] = load(name)
    return _cache[name]


def random_states(robot, count, orders, seed=0):
    rng = np.random.default_rng(seed)
    scales = [np.pi, 2.0, 5.0, 20.0, 100.0, 300.0, 1000.0][:orders]
    return [rng.uniform(-s, s, size=(robot.n, count)) for s in scales]


def evaluate(f: ca.Function, states):
    """All states at once (the Function mapped over the columns)."""
    return [np.array(x) for x in f.map(states[0].shape[1]).call(list(states))]


def assert_close(value, ref, what):
    err = np.abs(value - ref)
    bound = TOL * np.maximum(1.0, np.abs(ref))
    worst = np.unravel_index(np.argmax(err / bound), err.shape)
    assert np.all(err <= bound), f"{what}: error {err[worst]:.3e} at {worst}, reference {ref[worst]:.3e}"


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("name", ROBOTS)
def test_tau_and_dtau_match_pinocchio(name, formulation):
    robot = robot_of(name)
    model = robot.pinocchio_model
    data = model.createData()
    q, dq, ddq, d3q = random_states(robot, N_STATES, 4, seed=len(name))
    tau, dtau = evaluate(pc.inverse_dynamics(robot, order=1, formulation=formulation), [q, dq, ddq, d3q])
    tau_ref, dtau_ref = np.zeros_like(tau), np.zeros_like(dtau)
    for k in range(N_STATES):
        qp = robot.pinocchio_configuration(q[:, k])
        tau_ref[:, k] = pin.rnea(model, data, qp, dq[:, k], ddq[:, k])
        dtau_dq, dtau_dv, M = pin.computeRNEADerivatives(model, data, qp, dq[:, k], ddq[:, k])
        M = np.triu(M) + np.triu(M, 1).T
        dtau_ref[:, k] = dtau_dq @ dq[:, k] + dtau_dv @ ddq[:, k] + M @ d3q[:, k]
    assert_close(tau, tau_ref, f"{name} tau")
    assert_close(dtau, dtau_ref, f"{name} dtau")


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("name", ["panda", "kinova", "chain_prismatic_8"])
def test_derivatives_up_to_order_4_match_ad_of_an_independent_rnea(name, formulation):
    robot = robot_of(name)
    order = 4
    states = random_states(robot, 20, order + 3, seed=7)
    ours = evaluate(pc.inverse_dynamics(robot, order=order, formulation=formulation), states)
    ref = evaluate(ad_inverse_dynamics(robot.pinocchio_model, order=order), states)
    for j in range(order + 1):
        assert_close(ours[j], ref[j], f"{name} d^{j} tau")


@pytest.mark.parametrize("order", [0, 1, 2, 3])
def test_every_order_has_the_same_lower_derivatives(order):
    """Order k's outputs are the first k+1 outputs of order 4, inputs named as in the design."""
    robot = robot_of("ur5")
    f = pc.inverse_dynamics(robot, order=order)
    assert f.name_in() == ["q", "dq", "ddq", "d3q", "d4q", "d5q", "d6q"][: order + 3]
    assert f.name_out() == ["tau", "dtau", "ddtau", "d3tau", "d4tau"][: order + 1]
    states = random_states(robot, 5, 7, seed=3)
    full = evaluate(pc.inverse_dynamics(robot, order=4), states)
    part = evaluate(f, states[: order + 3])
    for j in range(order + 1):
        assert np.allclose(part[j], full[j], rtol=1e-12, atol=1e-12)


def test_ddtau_agrees_with_finite_differences_of_pinocchios_dtau():
    """tau'' along q(t) = sum c_j t^j / j!: central difference of Pinocchio's tau'(t)."""
    robot = robot_of("panda")
    model, data = robot.pinocchio_model, robot.pinocchio_model.createData()
    rng = np.random.default_rng(11)
    coeffs = rng.normal(size=(5, robot.n)) * [[1.0], [1.0], [3.0], [10.0], [30.0]]

    def derivs(t, upto):
        return [sum(coeffs[j] * t ** (j - i) / factorial(j - i) for j in range(i, 5)) for i in range(upto)]

    def dtau_pin(t):
        q, dq, ddq, d3q = derivs(t, 4)
        dtau_dq, dtau_dv, M = pin.computeRNEADerivatives(model, data, q, dq, ddq)
        M = np.triu(M) + np.triu(M, 1).T
        return dtau_dq @ dq + dtau_dv @ ddq + M @ d3q

    h = 1e-4
    fd = (dtau_pin(h) - dtau_pin(-h)) / (2 * h)
    ddtau = np.array(pc.inverse_dynamics(robot, order=2)(*derivs(0.0, 5))[2]).ravel()
    assert np.allclose(ddtau, fd, rtol=1e-6, atol=1e-5)


def test_forward_kinematics_matches_pinocchio_placements_velocities_accelerations():
    robot = robot_of("chain_prismatic_8")
    model, data = robot.pinocchio_model, robot.pinocchio_model.createData()
    fk = pc.forward_kinematics(robot, order=2)
    assert fk.name_out() == ["M", "MN", "L", "V", "dV", "ddV"]
    rng = np.random.default_rng(5)
    q, dq, ddq, d3q = rng.normal(size=(4, robot.n))
    out = dict(zip(fk.name_out(), fk(q, dq, ddq, d3q)))
    pin.forwardKinematics(model, data, q, dq, ddq)

    def spatial(motion, i):
        m = data.oMi[i + 1].act(motion)
        return np.r_[m.angular, m.linear]  # our twist order [w; v]

    for i in range(robot.n):
        # The body motor moves body coordinates to the base frame: its R, t are oMi.
        R, t = pc.algebra.motor_rotation_translation(np.array(out["MN"])[:, i])
        R, t = np.array(R), np.array(t).ravel()
        # Body frame of link i = joint frame of Pinocchio (inertias are given there).
        assert np.allclose(R, data.oMi[i + 1].rotation, atol=1e-12)
        assert np.allclose(t, data.oMi[i + 1].translation, atol=1e-12)
        assert np.allclose(np.array(out["V"])[:, i], spatial(data.v[i + 1], i), atol=1e-12)
        assert np.allclose(np.array(out["dV"])[:, i], spatial(data.a[i + 1], i), atol=1e-12)

    # ddV by a central difference of Pinocchio's spatial acceleration along q + t dq + ...
    def dV_at(t):
        qt = q + t * dq + t**2 / 2 * ddq + t**3 / 6 * d3q
        dqt = dq + t * ddq + t**2 / 2 * d3q
        ddqt = ddq + t * d3q
        pin.forwardKinematics(model, data, qt, dqt, ddqt)
        return np.column_stack([spatial(data.a[i + 1], i) for i in range(robot.n)])

    h = 1e-5
    assert np.allclose(np.array(out["ddV"]), (dV_at(h) - dV_at(-h)) / (2 * h), atol=1e-6)


def test_mx_expressions_give_the_same_numbers():
    robot = robot_of("ur5")
    states = random_states(robot, 1, 5, seed=2)
    qd = [ca.MX.sym(n, robot.n) for n in ["q", "dq", "ddq", "d3q", "d4q"]]
    f_mx = ca.Function("f", qd, pc.inverse_dynamics_expressions(robot, qd, order=2))
    a = [np.array(x) for x in f_mx(*states)]
    b = [np.array(x) for x in pc.inverse_dynamics(robot, order=2)(*states)]
    for x, y in zip(a, b):
        assert np.allclose(x, y, rtol=1e-12, atol=1e-12)


def test_bad_orders_and_sizes_are_refused():
    robot = robot_of("ur5")
    for order in (-1, 2.5, True, "2"):
        with pytest.raises(ValueError, match="order must be a non-negative integer"):
            pc.inverse_dynamics(robot, order=order)
    with pytest.raises(ValueError, match="formulation must be one of"):
        pc.inverse_dynamics(robot, order=1, formulation="magic")
    f = pc.inverse_dynamics(robot, order=0)
    with pytest.raises(RuntimeError, match=r"Input 0 \(q\) has mismatching shape"):
        f(np.zeros(5), np.zeros(6), np.zeros(6))
    qd = [ca.SX.sym("x", 6)] * 2 + [ca.SX.sym("y", 4)]
    with pytest.raises(ValueError, match="ddq must have 6 entries"):
        pc.inverse_dynamics_expressions(robot, qd, order=0)
    with pytest.raises(ValueError, match="order 1 needs q and 3 derivatives, got 3 inputs"):
        pc.inverse_dynamics_expressions(robot, qd, order=1)


def test_split_function_is_the_same_map():
    robot = robot_of("chain_prismatic_5")
    f, g = pc.inverse_dynamics(robot, order=2), pc.inverse_dynamics(robot, order=2, split=True)
    assert g.is_a("MXFunction") and len(g.find_functions()) == 2 * robot.n
    states = random_states(robot, 4, 5, seed=1)
    for a, b in zip(evaluate(f, states), evaluate(g, states)):
        assert np.allclose(a, b, rtol=1e-13, atol=1e-12)
    with pytest.raises(ValueError, match="split=True needs formulation='local'"):
        pc.inverse_dynamics(robot, order=1, formulation="paper", split=True)


def test_one_order_check_everywhere():
    """Inverse dynamics, forward kinematics, the POE baseline and the CLI refuse the same
    orders (True among them) with the same message."""
    from pga_casadi.baselines.poe import poe_inverse_dynamics
    from pga_casadi.cli import main

    robot = robot_of("ur5")
    for build in (pc.inverse_dynamics, pc.forward_kinematics,
                  lambda r, order: poe_inverse_dynamics(r, order)):
        for order in (-1, True, 2.0):
            with pytest.raises(ValueError, match="order must be a non-negative integer"):
                build(robot, order=order)
    with pytest.raises(ValueError, match=f"order {pc.MAX_ORDER + 1} is above the largest supported"):
        pc.inverse_dynamics(robot, order=pc.MAX_ORDER + 1)
    assert main(["info", "--robot", "ur5", "--order", str(pc.MAX_ORDER + 1)]) == 2


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_armature_adds_its_rotor_inertia_as_pinocchio_does(formulation):
    robot = load("ur5")  # a fresh copy: the armature is changed below
    rng = np.random.default_rng(21)
    robot.armature = rng.uniform(0.05, 0.5, robot.n)
    model = robot.pinocchio_model.copy()
    model.armature = robot.armature.copy()
    data = model.createData()
    q, dq, ddq = random_states(robot, N_STATES, 3, seed=22)
    for f in (pc.inverse_dynamics(robot, order=0, formulation=formulation),
              pc.inverse_dynamics(robot, order=0, split=True) if formulation == "local" else None):
        if f is None:
            continue
        tau = evaluate(f, [q, dq, ddq])[0]
        ref = np.column_stack([pin.rnea(model, data, q[:, k], dq[:, k], ddq[:, k])
                               for k in range(N_STATES)])
        assert_close(tau, ref, f"ur5 tau with armature ({formulation})")
        assert np.max(np.abs(robot.armature[:, None] * ddq)) > 1.0  # the term is not negligible
    # and the higher derivatives: AD of the independent RNEA, which adds model.armature too
    states = random_states(robot, 10, 6, seed=23)
    ours = evaluate(pc.inverse_dynamics(robot, order=3, formulation=formulation), states)
    ref = evaluate(ad_inverse_dynamics(model, order=3), states)
    for j in range(4):
        assert_close(ours[j], ref[j], f"ur5 d^{j} tau with armature")


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_custom_gravity_matches_pinocchio(formulation):
    g = np.array([1.5, -2.0, -7.0])
    built = pc.RobotModel.from_example_robot_data("panda", gravity=g)
    changed = load("panda")
    changed.gravity = g  # set after construction, as a user would
    model = changed.pinocchio_model.copy()
    model.gravity.linear = g
    data = model.createData()
    q, dq, ddq = random_states(changed, N_STATES, 3, seed=31)
    ref = np.column_stack([pin.rnea(model, data, q[:, k], dq[:, k], ddq[:, k])
                           for k in range(N_STATES)])
    for robot in (built, changed):
        tau = evaluate(pc.inverse_dynamics(robot, order=0, formulation=formulation), [q, dq, ddq])[0]
        assert_close(tau, ref, f"panda tau, gravity {g} ({formulation})")
    # the default gravity would be far off: the test sees gravity
    tau0 = evaluate(pc.inverse_dynamics(load("panda"), order=0), [q, dq, ddq])[0]
    assert np.max(np.abs(tau0 - ref)) > 1.0


@pytest.fixture(scope="module")
def polynomial_reference():
    """A 3-joint chain with a prismatic joint, q(t) = sum_k c_k t^k / k! with 14 generic
    coefficients, and tau(t), tau'(t), ..., tau^(9)(t) by CasADi AD in t (jtimes, 9 times) of
    the independent 3-vector RNEA evaluated along q(t): no PGA code, no Leibniz rule."""
    from pga_casadi.baselines.rnea import rnea_expression

    order = pc.MAX_ORDER
    robot = pc.RobotModel.from_pinocchio(random_chain(3, seed=5, prismatic_every=2), name="chain3")
    coeffs = np.random.default_rng(41).normal(size=(order + 5, robot.n)) * 0.5
    t = ca.SX.sym("t")
    q = [sum(ca.DM(coeffs[k]) * t ** (k - m) / factorial(k - m) for k in range(m, len(coeffs)))
         for m in range(3)]
    d = [rnea_expression(robot.pinocchio_model, q[0], q[1], q[2])]
    for _ in range(order):
        d.append(ca.jtimes(d[-1], t, ca.SX(1)))
    return robot, coeffs, ca.Function("tau_of_t", [t], d)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_orders_5_to_9_match_ad_in_time_of_an_independent_rnea(polynomial_reference, formulation):
    """Order 9 (the largest) gives every tau^(j), j = 0..9, along the polynomial motion."""
    from pga_casadi.trajectories import polynomial_motion

    robot, coeffs, reference = polynomial_reference
    order = pc.MAX_ORDER
    assert order == 9 and "prismatic" in robot.joint_types
    times = [-0.3, 0.0, 0.4]
    states = [np.column_stack([polynomial_motion(coeffs, t, order + 3)[j] for t in times])
              for j in range(order + 3)]
    ours = evaluate(pc.inverse_dynamics(robot, order=order, formulation=formulation), states)
    ref = [np.column_stack([np.array(reference(t)[j]).ravel() for t in times])
           for j in range(order + 1)]
    for j in range(order + 1):
        assert_close(ours[j], ref[j], f"chain3 d^{j} tau")
