"""Inertial parameters, payload, gravity and armature as inputs; the regressor and its time
derivatives; base parameters. References: Pinocchio (``rnea`` of a model holding the same
parameters, ``computeJointTorqueRegressor``, ``appendBodyToJoint``), CasADi AD (``jtimes``) and
central finite differences in time of Pinocchio's regressor along a polynomial trajectory."""

from __future__ import annotations

from math import factorial

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import pga_casadi as pc
from pga_casadi import parameters as P
from pga_casadi.base_parameters import sample_states, stacked_regressor
from pga_casadi.dynamics import parameterised_expressions
from pga_casadi.kinematics import INPUT_NAMES
from pga_casadi.testing.chains import random_chain

TOL = 1e-9


def _chain():
    return pc.RobotModel.from_pinocchio(random_chain(5, seed=4, prismatic_every=2), name="chain5")


_cache = {}


def robot_of(name: str) -> pc.RobotModel:
    if name not in _cache:
        _cache[name] = _chain() if name == "chain5" else pc.RobotModel.from_example_robot_data(name)
    return _cache[name]


def states(robot, count, orders, seed=0):
    rng = np.random.default_rng(seed)
    scales = [np.pi, 2.0, 5.0, 20.0, 100.0, 300.0][:orders]
    return [rng.uniform(-s, s, size=(robot.n, count)) for s in scales]


def evaluate(f, inputs):
    count = max(np.shape(x)[1] for x in inputs if np.ndim(x) == 2)
    return [np.array(y) for y in f.map(count).call([np.asarray(x, dtype=float) for x in inputs])]


def random_physical_parameters(n, rng) -> np.ndarray:
    """Random rigid bodies (masses 0.2-5 kg, c within 0.3 m, principal moments with the triangle
    inequality, random principal axes), as Pinocchio builds them from mass, lever and inertia."""
    out = []
    for _ in range(n):
        moments = rng.uniform(0.01, 0.2, 3)
        moments[2] = rng.uniform(abs(moments[0] - moments[1]), moments[0] + moments[1])
        R = pin.exp3(rng.normal(size=3))
        inertia = pin.Inertia(rng.uniform(0.2, 5.0), rng.uniform(-0.3, 0.3, 3), R @ np.diag(moments) @ R.T)
        out.append(inertia.toDynamicParameters())
    return np.concatenate(out)


def pinocchio_with(robot, pi):
    """A copy of the robot's Pinocchio model holding the parameters pi (10n)."""
    model = robot.pinocchio_model.copy()
    for i in range(robot.n):
        model.inertias[i + 1] = pin.Inertia.FromDynamicParameters(pi[10 * i : 10 * i + 10])
    return model


def rnea_columns(robot, model, q, dq, ddq):
    data = model.createData()
    return np.column_stack([
        pin.rnea(model, data, robot.pinocchio_configuration(q[:, k]), dq[:, k], ddq[:, k])
        for k in range(q.shape[1])
    ])


def assert_close(value, ref, what, tol=TOL):
    err = np.abs(np.asarray(value) - ref)
    bound = tol * np.maximum(1.0, np.abs(ref))
    worst = np.unravel_index(np.argmax(err / bound), err.shape)
    assert np.all(err <= bound), f"{what}: error {err[worst]:.3e} at {worst}, reference {ref[worst]:.3e}"


# --- conventions ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["panda", "chain5"])
def test_model_parameters_are_pinocchios(name):
    robot = robot_of(name)
    model = robot.pinocchio_model
    ref = np.concatenate([model.inertias[j].toDynamicParameters() for j in range(1, model.njoints)])
    assert np.allclose(P.model_parameters(robot), ref, rtol=0, atol=1e-14)
    assert P.parameter_names(robot)[:10] == ["m_1", "mcx_1", "mcy_1", "mcz_1", "Ixx_1", "Ixy_1",
                                              "Iyy_1", "Ixz_1", "Iyz_1", "Izz_1"]


def test_frame_change_matches_pinocchio_se3_action():
    rng = np.random.default_rng(1)
    pi = random_physical_parameters(1, rng)
    placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
    ref = placement.act(pin.Inertia.FromDynamicParameters(pi)).toDynamicParameters()
    T = P.frame_change(placement.rotation, placement.translation)
    assert np.allclose(T @ pi, ref, rtol=0, atol=1e-13)


# --- parameterised inverse dynamics -----------------------------------------------------------


@pytest.mark.parametrize("name", ["panda", "ur5", "chain5"])
def test_inertia_input_at_the_models_own_parameters_is_the_folded_function(name):
    robot = robot_of(name)
    x = states(robot, 10, 5, seed=2)
    folded = evaluate(pc.inverse_dynamics(robot, order=2), x)
    f = pc.inverse_dynamics(robot, order=2, parameters="inertia")
    assert f.name_in() == INPUT_NAMES[:5] + ["pi"]
    pi = np.tile(P.model_parameters(robot)[:, None], (1, 10))
    for a, b in zip(evaluate(f, x + [pi]), folded):
        assert_close(a, b, f"{name} tau^(j) with pi input", tol=1e-12)


@pytest.mark.parametrize("name", ["panda", "chain5"])
def test_without_parameters_the_function_and_its_instruction_count_are_unchanged(name):
    robot = robot_of(name)
    qd = [ca.SX.sym(INPUT_NAMES[j], robot.n) for j in range(5)]
    unparameterised = ca.Function("f", qd, ca.cse(pc.inverse_dynamics_expressions(robot, qd, 2)))
    for parameters in (None, (), ""):
        f = pc.inverse_dynamics(robot, order=2, parameters=parameters)
        assert f.n_instructions() == unparameterised.n_instructions()
        assert f.name_in() == INPUT_NAMES[:5] and f.n_in() == 5


@pytest.mark.parametrize("name", ["panda", "ur5", "chain5"])
def test_tau_with_random_parameters_matches_rnea_of_a_model_holding_them(name):
    robot = robot_of(name)
    rng = np.random.default_rng(len(name))
    q, dq, ddq = states(robot, 8, 3, seed=3)
    f = pc.inverse_dynamics(robot, order=0, parameters="inertia")
    Y = pc.regressor(robot, order=0)
    for _ in range(3):
        pi = random_physical_parameters(robot.n, rng)
        ref = rnea_columns(robot, pinocchio_with(robot, pi), q, dq, ddq)
        tau = evaluate(f, [q, dq, ddq, np.tile(pi[:, None], (1, 8))])[0]
        assert_close(tau, ref, f"{name} tau(pi)")
        Ys = evaluate(Y, [q, dq, ddq])[0]
        Y_pi = np.column_stack([Ys[:, 10 * robot.n * k : 10 * robot.n * (k + 1)] @ pi for k in range(8)])
        assert_close(Y_pi, ref, f"{name} Y pi")


@pytest.mark.parametrize("name", ["panda", "chain5"])
def test_regressor_matches_pinocchios_joint_torque_regressor(name):
    robot = robot_of(name)
    model = robot.pinocchio_model
    data = model.createData()
    f = pc.regressor(robot, order=0)
    assert f.name_out() == ["Y"] and f.size_out(0) == (robot.n, 10 * robot.n)
    q, dq, ddq = states(robot, 6, 3, seed=4)
    for k in range(6):
        Y = np.array(f(q[:, k], dq[:, k], ddq[:, k]))
        ref = pin.computeJointTorqueRegressor(model, data, robot.pinocchio_configuration(q[:, k]),
                                              dq[:, k], ddq[:, k])
        assert_close(Y, ref, f"{name} Y at state {k}")


def test_regressor_time_derivatives_match_ad_and_finite_differences_of_pinocchios_regressor():
    """Along q(t) = sum_j c_j t^j / j!: dY, ddY against CasADi jtimes of Y(q, dq, ddq) and
    against central differences in t of pin.computeJointTorqueRegressor."""
    robot = robot_of("panda")
    n = robot.n
    model, data = robot.pinocchio_model, robot.pinocchio_model.createData()
    rng = np.random.default_rng(9)
    coeffs = rng.normal(size=(6, n)) * np.array([1.0, 1.0, 3.0, 10.0, 30.0, 30.0])[:, None]

    def derivs(t, count):
        return [sum(coeffs[j] * t ** (j - i) / factorial(j - i) for j in range(i, 6)) for i in range(count)]

    dY_fun = pc.regressor(robot, order=2)
    Y, dY, ddY = [np.array(y) for y in dY_fun(*derivs(0.0, 5))]
    # AD: Y as a function of (q, dq, ddq), differentiated along (dq, ddq, d3q) twice
    x = [ca.SX.sym(nm, n) for nm in INPUT_NAMES[:5]]
    Y0 = pc.regressor(robot, order=0)(x[0], x[1], x[2])
    d1 = ca.jtimes(Y0, ca.vertcat(*x[:3]), ca.vertcat(*x[1:4]))
    d2 = ca.jtimes(d1, ca.vertcat(*x[:4]), ca.vertcat(*x[1:5]))
    ad = ca.Function("ad", x, [d1, d2])
    ad1, ad2 = [np.array(y) for y in ad(*derivs(0.0, 5))]
    assert_close(dY, ad1, "dY vs AD")
    assert_close(ddY, ad2, "ddY vs AD")

    def Y_pin(t):
        q, dq, ddq = derivs(t, 3)
        return pin.computeJointTorqueRegressor(model, data, q, dq, ddq)

    h = 1e-3
    fd1 = (Y_pin(h) - Y_pin(-h)) / (2 * h)
    fd2 = (Y_pin(h) - 2 * Y_pin(0.0) + Y_pin(-h)) / h**2
    assert_close(Y, Y_pin(0.0), "Y vs Pinocchio")
    assert np.allclose(dY, fd1, rtol=1e-5, atol=1e-5 * np.abs(fd1).max())
    assert np.allclose(ddY, fd2, rtol=1e-4, atol=1e-4 * np.abs(fd2).max())
    assert np.abs(ddY).max() > 1.0  # the comparison is not between zeros


# --- payload, gravity, armature -----------------------------------------------------------------


def test_payload_input_matches_a_pinocchio_model_with_the_body_appended():
    robot = robot_of("panda")
    model = robot.pinocchio_model
    frame = model.frames[model.getFrameId("panda_link8")]
    carried = pc.Payload(1.3, (0.02, -0.01, 0.05), np.diag([0.004, 0.005, 0.003]), frame="panda_link8")
    payload = carried.parameters()
    ref_model = model.copy()
    body = pin.Inertia.FromDynamicParameters(payload)
    ref_model.appendBodyToJoint(frame.parentJoint, body, frame.placement)
    q, dq, ddq, d3q, d4q = states(robot, 6, 5, seed=5)
    ref = rnea_columns(robot, ref_model, q, dq, ddq)
    f = pc.inverse_dynamics(robot, order=2, parameters=("payload", "inertia"), payload_frame="panda_link8")
    assert f.name_in()[5:] == ["pi", "payload"]
    pi = np.tile(P.model_parameters(robot)[:, None], (1, 6))
    out = evaluate(f, [q, dq, ddq, d3q, d4q, pi, np.tile(payload[:, None], (1, 6))])
    assert_close(out[0], ref, "tau with payload input")
    # the payload folded into a model, and the payload columns of the regressor
    folded = evaluate(pc.inverse_dynamics(carried.attach(robot), order=2),
                      [q, dq, ddq, d3q, d4q])
    for a, b in zip(out, folded):
        assert_close(a, b, "payload input vs folded payload", tol=1e-12)
    Y = evaluate(pc.regressor(robot, order=0, payload=True, payload_frame="panda_link8"), [q, dq, ddq])[0]
    p = 10 * robot.n + 10
    full = np.concatenate([P.model_parameters(robot), payload])
    Y_pi = np.column_stack([Y[:, p * k : p * (k + 1)] @ full for k in range(6)])
    assert_close(Y_pi, ref, "Y [pi; payload]")
    # default frame: the last link's body frame, i.e. Pinocchio's joint 7 frame
    g = pc.inverse_dynamics(robot, order=0, parameters="payload")
    ref_model = model.copy()
    ref_model.appendBodyToJoint(robot.n, pin.Inertia.FromDynamicParameters(payload), pin.SE3.Identity())
    out = evaluate(g, [q, dq, ddq, np.tile(payload[:, None], (1, 6))])[0]
    assert_close(out, rnea_columns(robot, ref_model, q, dq, ddq), "payload in the default frame")


C_PAYLOAD = np.array([0.02, -0.01, 0.05])
I_PAYLOAD = np.array([[4e-3, 1e-3, 0.0], [1e-3, 5e-3, -5e-4], [0.0, -5e-4, 3e-3]])


def test_payload_parameters_are_pinocchios_and_round_trip():
    payload = pc.Payload(1.3, C_PAYLOAD, I_PAYLOAD, frame="panda_hand")
    np.testing.assert_allclose(payload.parameters(),
                               pin.Inertia(1.3, C_PAYLOAD, I_PAYLOAD).toDynamicParameters(),
                               rtol=1e-14, atol=1e-16)
    back = pc.Payload.from_parameters(payload.parameters(), "panda_hand")
    np.testing.assert_allclose(back.centre, C_PAYLOAD, rtol=1e-14)
    np.testing.assert_allclose(back.inertia, I_PAYLOAD, rtol=1e-12, atol=1e-16)
    assert back.mass == 1.3 and back.frame == "panda_hand"
    assert payload == pc.Payload(1.3, C_PAYLOAD.tolist(), I_PAYLOAD, "panda_hand")
    assert payload != pc.Payload(1.3, C_PAYLOAD, I_PAYLOAD)


@pytest.mark.parametrize("frame, joint", [
    (None, 7),                # the last link's body frame
    ("panda_joint4", 4),      # a joint's frame, mid-chain
    ("panda_link8", 7),       # the flange: offset along z
    ("panda_hand", 7),        # rotated about z
    ("panda_hand_tcp", 7),    # rotated and offset
])
def test_payload_attached_is_pinocchios_appended_body(frame, joint):
    """Both conversions against Pinocchio's own: the body appended with ``appendBodyToJoint``
    of ``pin.Inertia(m, c, I)`` at the frame's placement, compared by pin.rnea. ``attach``:
    our inverse dynamics of the loaded robot and its Pinocchio model; ``attach_pinocchio``:
    the Pinocchio model alone. The robot and its model are not modified."""
    robot = robot_of("panda")
    model = robot.pinocchio_model
    before = np.array([model.inertias[j].toDynamicParameters() for j in range(model.njoints)])
    inertias = robot.inertias.copy()
    placement = pin.SE3.Identity() if frame is None or frame.startswith("panda_joint") else \
        model.frames[model.getFrameId(frame)].placement
    reference = model.copy()
    reference.appendBodyToJoint(joint, pin.Inertia(1.3, C_PAYLOAD, I_PAYLOAD), placement)
    payload = pc.Payload(1.3, C_PAYLOAD, I_PAYLOAD, frame=frame)
    q, dq, ddq = states(robot, 6, 3, seed=7)
    expected = rnea_columns(robot, reference, q, dq, ddq)
    assert np.abs(expected - rnea_columns(robot, model, q, dq, ddq)).max() > 1e-2  # it is felt
    loaded = payload.attach(robot)
    tau = evaluate(pc.inverse_dynamics(loaded, order=0), [q, dq, ddq])[0]
    assert_close(tau, expected, f"attach: our tau vs pin.rnea ({frame})")
    assert_close(rnea_columns(robot, loaded.pinocchio_model, q, dq, ddq), expected,
                 f"attach: its Pinocchio model ({frame})")
    appended = payload.attach_pinocchio(model)
    assert_close(rnea_columns(robot, appended, q, dq, ddq), expected, f"attach_pinocchio ({frame})")
    np.testing.assert_array_equal([model.inertias[j].toDynamicParameters() for j in range(model.njoints)],
                                  before)
    np.testing.assert_array_equal(robot.inertias, inertias)


def test_payload_attach_refuses_a_frame_the_robot_lacks():
    robot = robot_of("panda")
    for bad in ("flange", "panda_link0"):  # unknown; on the fixed base
        with pytest.raises(ValueError, match=f"payload frame '{bad}'"):
            pc.Payload(1.0, frame=bad).attach(robot)
        with pytest.raises(ValueError, match=f"payload frame '{bad}'"):
            pc.Payload(1.0, frame=bad).attach_pinocchio(robot.pinocchio_model)
    with pytest.raises(ValueError, match="attach_pinocchio needs a pinocchio.Model"):
        pc.Payload(1.0).attach_pinocchio(robot)
    with pytest.raises(ValueError, match="payload frame 'flange'"):
        pc.Payload(0.0, frame="flange").attach(robot)  # massless, still checked
    assert pc.Payload(0.0, frame="panda_hand").attach(robot) is robot  # no payload


@pytest.mark.parametrize("kwargs, message", [
    (dict(mass=-0.5), r"payload mass must be a non-negative finite number \[kg\], got -0.5"),
    (dict(mass=float("inf")), "payload mass must be a non-negative finite number"),
    (dict(mass="1"), "payload mass must be a number"),
    (dict(mass=1.0, centre=(0.0, 0.1)), r"payload centre must have shape \(3,\)"),
    (dict(mass=1.0, centre=(0.0, np.nan, 0.0)), "payload centre must be finite"),
    (dict(mass=1.0, inertia=np.eye(2)), r"payload inertia must have shape \(3, 3\)"),
    (dict(mass=1.0, inertia=[[1e-3, 1e-4, 0], [0, 1e-3, 0], [0, 0, 1e-3]]),
     "payload inertia must be symmetric"),
    (dict(mass=1.0, inertia=-1e-3 * np.eye(3)),
     "payload: inertia about the centre of mass is not positive semidefinite"),
    (dict(mass=1.0, inertia=np.diag([0.1, 0.1, 0.3])),
     "payload: principal moments of the inertia .* break the triangle inequality"),
    (dict(mass=1.0, frame=7), "payload frame must be a frame name"),
])
def test_payload_refuses_what_is_no_rigid_body(kwargs, message):
    with pytest.raises(ValueError, match=message):
        pc.Payload(**kwargs)


def test_gravity_and_armature_inputs_match_pinocchio():
    robot = robot_of("chain5")
    gravity = np.array([1.5, -4.0, -8.7])
    armature = np.array([0.1, 0.0, 0.3, 0.05, 0.2])
    model = robot.pinocchio_model.copy()
    model.gravity.linear = gravity
    model.armature = armature
    q, dq, ddq = states(robot, 5, 3, seed=6)
    f = pc.inverse_dynamics(robot, order=0, parameters="armature,gravity")
    assert f.name_in() == ["q", "dq", "ddq", "gravity", "armature"]
    out = evaluate(f, [q, dq, ddq, np.tile(gravity[:, None], (1, 5)), np.tile(armature[:, None], (1, 5))])[0]
    assert_close(out, rnea_columns(robot, model, q, dq, ddq), "gravity and armature inputs")


# --- base parameters --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["panda", "chain5"])
def test_base_parameters_reproduce_tau_and_their_count_is_the_svd_rank(name):
    robot = robot_of(name)
    base = pc.base_parameters(robot)
    W = stacked_regressor(robot, sample_states(robot, 60, seed=123))  # other states than the QR's
    assert base.count == np.linalg.matrix_rank(W)
    assert base.singular_values[base.count - 1] > 1e-6 > base.singular_values[base.count]
    rng = np.random.default_rng(7)
    for _ in range(3):
        pi = random_physical_parameters(robot.n, rng)
        tau = W @ pi
        assert_close(base.columns(W) @ base.of(pi), tau, f"{name} Y_1 beta")
        assert_close(W @ base.parameters(base.of(pi)), tau, f"{name} Y pi(beta)")
    if name == "panda":
        assert base.count == 43  # 70 parameters, 27 not identifiable (Gaz et al. 2019 find 43)


# --- bad input ----------------------------------------------------------------------------------


def test_bad_input_is_refused_with_a_clear_message():
    robot = robot_of("panda")
    qd = [ca.SX.sym(nm, robot.n) for nm in INPUT_NAMES[:3]]
    with pytest.raises(ValueError, match="pi must have 70 entries"):
        parameterised_expressions(robot, qd, 0, pi=ca.SX.sym("pi", 69))
    with pytest.raises(ValueError, match="payload_frame 'flange' is not a frame of robot 'panda'"):
        pc.inverse_dynamics(robot, order=0, parameters="payload", payload_frame="flange")
    with pytest.raises(ValueError, match="payload_frame 'flange' is not a frame"):
        pc.regressor(robot, order=0, payload=True, payload_frame="flange")
    with pytest.raises(ValueError, match="payload mass must be a non-negative number, got -1"):
        P.payload_parameters(-1.0)
    bad = P.payload_parameters(1.0)
    bad[0] = -1.0
    with pytest.raises(ValueError, match="payload: mass must be non-negative"):
        pc.Payload.from_parameters(bad)
    with pytest.raises(ValueError, match="triangle inequality"):
        P.payload_parameters(1.0, inertia_com=np.diag([0.1, 0.1, 0.3]))
    with pytest.raises(ValueError, match="payload must have 10 entries"):
        pc.Payload.from_parameters(np.zeros(9))
    with pytest.raises(ValueError, match="unknown parameter 'mass'"):
        pc.inverse_dynamics(robot, order=0, parameters="inertia,mass")
    with pytest.raises(ValueError, match="needs 'payload' in parameters"):
        pc.inverse_dynamics(robot, order=0, parameters="inertia", payload_frame="panda_link8")
    with pytest.raises(ValueError, match="formulation='local' and split=False"):
        pc.inverse_dynamics(robot, order=0, parameters="inertia", split=True)
    base = pc.base_parameters(robot, states=20)
    with pytest.raises(ValueError, match="pi must have 70 entries"):
        base.of(np.zeros(71))
    with pytest.raises(ValueError, match="states = 5 gives 35 rows for 70 parameters"):
        pc.base_parameters(robot, states=5)


# --- C export ---------------------------------------------------------------------------------


def test_c_export_takes_parameters_and_payload_at_run_time(tmp_path):
    """The compiled library with pi and payload as inputs gives Pinocchio's torques of a model
    with the payload appended, for two payloads passed at run time to the same library."""
    robot = robot_of("panda")
    result = pc.codegen.export_c(robot, tmp_path, name="panda_param", order=1,
                                 parameters="inertia,payload", payload_frame="panda_link8",
                                 optimization="-O1")
    ext = ca.external("panda_param", str(result.library))
    assert ext.n_in() == 6
    header = result.header.read_text()
    assert "arg[4]   pi               70" in header and "arg[5]   payload          10" in header
    model = robot.pinocchio_model
    frame = model.frames[model.getFrameId("panda_link8")]
    q, dq, ddq, d3q = states(robot, 1, 4, seed=8)
    pi = P.model_parameters(robot)
    for mass in (0.5, 2.0):
        payload = P.payload_parameters(mass, com=(0.0, 0.03, 0.04))
        ref_model = model.copy()
        ref_model.appendBodyToJoint(frame.parentJoint, pin.Inertia.FromDynamicParameters(payload),
                                    frame.placement)
        tau = np.array(ext(q, dq, ddq, d3q, pi, payload)[0]).ravel()
        assert_close(tau, rnea_columns(robot, ref_model, q, dq, ddq).ravel(), f"C tau, payload {mass} kg")


def test_cli_exports_the_regressor_with_payload_columns(tmp_path):
    from pga_casadi.cli import main

    assert main(["export", "--robot", "panda", "--order", "0", "--regressor", "--parameters", "payload",
                 "--payload-frame", "panda_link8", "--opt-level", "1", "--out", str(tmp_path)]) == 0
    ext = ca.external("panda_regressor", str(tmp_path / "libpanda_regressor.so"))
    robot = robot_of("panda")
    model = robot.pinocchio_model
    q, dq, ddq = states(robot, 1, 3, seed=9)
    Y = np.array(ext(q, dq, ddq))  # one output: the matrix itself
    assert Y.shape == (7, 80)
    ref = pin.computeJointTorqueRegressor(model, model.createData(), q.ravel(), dq.ravel(), ddq.ravel())
    assert_close(Y[:, :70], ref, "C regressor")
    frame = model.frames[model.getFrameId("panda_link8")]
    T = P.frame_change(frame.placement.rotation, frame.placement.translation)
    assert_close(Y[:, 70:], ref[:, 60:70] @ T, "C regressor, payload columns")
    assert main(["export", "--robot", "panda", "--order", "0", "--parameters", "inertia,mass",
                 "--out", str(tmp_path)]) == 2
