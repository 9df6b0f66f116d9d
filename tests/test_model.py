"""RobotModel constructors: the paper's Panda data, DH tables, URDF errors, locking."""

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import pga_casadi as pc

# The paper, Sect. 4.1: L_i^0 (e23, e31, e12, e01, e02, e03) and M_i^0 (1, e23, ..., e0123).
PAPER_LINES = np.array(
    [
        [0, 0, 1, 0, 0, 0],
        [0, 1, 0, -0.333, 0, 0],
        [0, 0, 1, 0, 0, 0],
        [0, -1, 0, 0.649, 0, -0.0825],
        [0, 0, 1, 0, 0, 0],
        [0, -1, 0, 1.033, 0, 0],
        [0, 0, -1, 0, 0.088, 0],
    ]
)
PAPER_MOTORS = np.array(
    [
        [1, 0, 0, 0, 0, 0, 0.1665, 0],
        [0.7071, -0.7071, 0, 0, 0, -0.1177, 0.1177, 0],
        [1, 0, 0, 0, 0, 0, 0.3245, 0],
        [0.7071, 0.7071, 0, 0, 0.0292, 0.2295, 0.2295, 0.0292],
        [1, 0, 0, 0, 0, 0, 0.5165, 0],
        [0.7071, 0.7071, 0, 0, 0, 0.3652, 0.3652, 0],
        [0, 1, 0, 0, 0, 0.5165, 0, 0.044],
    ]
)
# Fig. 1(b): modified DH (a_{i-1}, alpha_{i-1}, d_i, theta_i) of the Panda.
PANDA_DH = [
    (0, 0, 0.333, 0),
    (0, -np.pi / 2, 0, 0),
    (0, np.pi / 2, 0.316, 0),
    (0.0825, np.pi / 2, 0, 0),
    (-0.0825, -np.pi / 2, 0.384, 0),
    (0, np.pi / 2, 0, 0),
    (0.088, np.pi / 2, 0, 0),
]


def same_up_to_sign(a, b, atol):
    return min(np.abs(a - b).max(), np.abs(a + b).max()) < atol


@pytest.fixture(scope="module")
def panda():
    return pc.RobotModel.from_example_robot_data("panda")


def test_panda_from_example_robot_data_has_the_papers_lines_and_motors(panda):
    assert panda.n == 7
    assert panda.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    for i in range(7):
        assert same_up_to_sign(panda.lines[i], PAPER_LINES[i], 1e-12)
        assert same_up_to_sign(panda.home_motors[i], PAPER_MOTORS[i], 5e-5)  # paper: 4 digits


def test_dh_constructor_reproduces_the_paper_and_the_urdf_dynamics(panda):
    inertias = [panda.inertias[i] for i in range(7)]  # same link frames as the DH frames
    dh = pc.RobotModel.from_dh(PANDA_DH, inertias)
    for i in range(7):
        assert same_up_to_sign(dh.lines[i], PAPER_LINES[i], 1e-12)
        assert same_up_to_sign(dh.home_motors[i], PAPER_MOTORS[i], 5e-5)
    model, data = panda.pinocchio_model, panda.pinocchio_model.createData()
    f = pc.inverse_dynamics(dh, order=0)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, dq, ddq = rng.normal(size=(3, 7))
        ref = pin.rnea(model, data, q, dq, ddq)
        assert np.allclose(np.array(f(q, dq, ddq)).ravel(), ref, atol=1e-9)


def test_dh_inertia_tuples_and_prismatic_rows():
    robot = pc.RobotModel.from_dh(
        [(0, 0, 0.1, 0), (0.2, np.pi / 3, 0.0, 0.1)],
        [(1.0, [0, 0, 0.1], np.eye(3) * 0.01), np.eye(6)],
        joint_types=["revolute", "prismatic"],
    )
    assert robot.joint_types == ["revolute", "prismatic"]
    assert np.allclose(robot.lines[1][:3], 0)  # an ideal line
    assert robot.inertias[0][0, 3] == pytest.approx(1.0)  # m I3 block
    with pytest.raises(ValueError, match="dh must be an"):
        pc.RobotModel.from_dh([(0, 0, 1)], [np.eye(6)])
    with pytest.raises(ValueError, match="inertias has 1 entries for 2 DH rows"):
        pc.RobotModel.from_dh([(0, 0, 1, 0)] * 2, [np.eye(6)])


def test_spatial_inertia_is_eq_68():
    m, c, Ic = 2.0, np.array([0.1, -0.2, 0.3]), np.diag([0.1, 0.2, 0.3])
    N = pc.model.spatial_inertia(m, c, Ic)
    w, v = np.array([0.3, -1.0, 2.0]), np.array([1.0, 0.5, -0.2])
    p = N @ np.r_[w, v]
    # linear momentum m (v + w x c), angular momentum about the origin c x p + Ic w
    lin = m * (v + np.cross(w, c))
    assert np.allclose(p[:3], lin)
    assert np.allclose(p[3:], np.cross(c, lin) + Ic @ w)


@pytest.mark.parametrize("name", ["panda", "ur3", "ur5", "kinova", "z1", "double_pendulum"])
def test_example_robot_data_model_without_geometry_is_the_loaders_model(name):
    """The model read from the URDF alone (no meshes) is example-robot-data's own model: the
    same joints, placements, inertias, armature and limits."""
    import example_robot_data as erd
    from example_robot_data import robots_loader

    from pga_casadi.model import _LOADER_FIXES, _example_robot_model

    fast = _example_robot_model(name)
    ref = (getattr(robots_loader, _LOADER_FIXES[name])().robot.model if name in _LOADER_FIXES
           else erd.load(name).model)
    assert list(fast.names) == list(ref.names) and fast.nq == ref.nq
    for a, b in zip(fast.jointPlacements, ref.jointPlacements):
        assert np.array_equal(a.homogeneous, b.homogeneous)
    for a, b in zip(fast.inertias, ref.inertias):
        assert np.array_equal(a.toDynamicParameters(), b.toDynamicParameters())
    for field in ("armature", "rotorInertia", "lowerPositionLimit", "upperPositionLimit",
                  "velocityLimit", "effortLimit", "friction", "damping"):
        assert np.array_equal(getattr(fast, field), getattr(ref, field)), field


def test_example_robot_data_loaders_that_do_more_keep_the_wrapper():
    """A free flyer (the wrapper bounds its coordinates), rotor parameters (read from the SRDF)
    and an unknown name go through example-robot-data's own loader."""
    from pga_casadi.model import _example_robot_model

    assert _example_robot_model("solo12") is None
    assert _example_robot_model("talos_arm") is None
    assert _example_robot_model("no_such_robot") is None
    with pytest.raises(ValueError, match="no_such_robot"):
        pc.RobotModel.from_example_robot_data("no_such_robot")


def test_continuous_joints_are_one_angle():
    kinova = pc.RobotModel.from_example_robot_data("kinova")
    assert kinova.n == 6 and kinova.pinocchio_model.nq == 9
    q = np.linspace(-2, 2, 6)
    qp = kinova.pinocchio_configuration(q)
    assert qp.shape == (9,)
    assert np.allclose(qp[:2], [np.cos(-2), np.sin(-2)])


URDF = """\
<robot name="test">
  <link name="base"/>
  <link name="a"><inertial><mass value="1"/><origin xyz="0 0 0.1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="b"><inertial><mass value="1"/><origin xyz="0 0 0.1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="c"><inertial><mass value="0.5"/><origin xyz="0 0 0.05"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tool"><inertial><mass value="0.2"/><origin xyz="0 0 0.02"/>
    <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <joint name="j2" type="{j2}"><parent link="a"/><child link="b"/><origin xyz="0 0 0.2" rpy="0.3 0 0"/>
    <axis xyz="0 1 1"/><limit lower="-1" upper="1" effort="10" velocity="2"/>{mimic}</joint>
  <joint name="j3" type="prismatic"><parent link="b"/><child link="c"/><origin xyz="0.1 0 0.2"/>
    <axis xyz="1 0 0"/><limit lower="-0.1" upper="0.1" effort="10" velocity="1"/></joint>
  <joint name="flange" type="fixed"><parent link="c"/><child link="tool"/>
    <origin xyz="0 0 0.1"/></joint>
</robot>
"""


def write_urdf(tmp_path, j2="revolute", mimic=""):
    path = tmp_path / "robot.urdf"
    path.write_text(URDF.format(j2=j2, mimic=mimic))
    return str(path)


def test_urdf_with_fixed_and_unaligned_joints_matches_pinocchio(tmp_path):
    path = write_urdf(tmp_path)
    robot = pc.RobotModel.from_urdf(path)
    assert robot.joint_names == ["j1", "j2", "j3"]
    assert robot.joint_types == ["revolute", "revolute", "prismatic"]
    assert np.allclose(robot.upper, [3, 1, 0.1]) and np.allclose(robot.velocity_limit, [2, 2, 1])
    model = pin.buildModelFromUrdf(path)  # the fixed tool merges into link c
    data = model.createData()
    f = pc.inverse_dynamics(robot, order=0)
    q, dq, ddq = np.random.default_rng(1).normal(size=(3, 3))
    assert np.allclose(np.array(f(q, dq, ddq)).ravel(), pin.rnea(model, data, q, dq, ddq), atol=1e-12)


def test_locked_joints_merge_into_the_parent_body(tmp_path):
    path = write_urdf(tmp_path)
    robot = pc.RobotModel.from_urdf(path, locked_joints={"j2": 0.4})
    assert robot.joint_names == ["j1", "j3"]
    full = pin.buildModelFromUrdf(path)
    q_ref = np.array([0.0, 0.4, 0.0])
    reduced = pin.buildReducedModel(full, [full.getJointId("j2")], q_ref)
    f = pc.inverse_dynamics(robot, order=0)
    q, dq, ddq = np.random.default_rng(2).normal(size=(3, 2))
    ref = pin.rnea(reduced, reduced.createData(), q, dq, ddq)
    assert np.allclose(np.array(f(q, dq, ddq)).ravel(), ref, atol=1e-12)


@pytest.mark.parametrize("j2", ["floating", "planar"])
def test_unsupported_urdf_joint_is_named_with_a_hint(tmp_path, j2):
    path = write_urdf(tmp_path, j2=j2)
    with pytest.raises(ValueError, match=rf"joint 'j2' has unsupported type '{j2}'.*locked_joints="):
        pc.RobotModel.from_urdf(path)


def test_mimic_joint_is_named_and_can_be_locked(tmp_path):
    path = write_urdf(tmp_path, mimic='<mimic joint="j1" multiplier="1"/>')
    with pytest.raises(ValueError, match=r"joint 'j2' \(type 'revolute'\) is a mimic joint.*locked_joints="):
        pc.RobotModel.from_urdf(path)
    assert pc.RobotModel.from_urdf(path, locked_joints=["j2"]).n == 2


def test_unknown_locked_joint_is_named(tmp_path):
    with pytest.raises(ValueError, match=r"locked_joints names unknown joint\(s\) \['nope'\]"):
        pc.RobotModel.from_urdf(write_urdf(tmp_path), locked_joints=["nope"])
    with pytest.raises(ValueError, match=r"unknown joint\(s\) \['panda_finger_joint3'\]"):
        pc.RobotModel.from_example_robot_data("panda", locked_joints=["panda_finger_joint3"])


def test_unreadable_urdf_is_named(tmp_path):
    with pytest.raises(ValueError, match="cannot read URDF"):
        pc.RobotModel.from_urdf(str(tmp_path / "missing.urdf"))


def test_pinocchio_joint_types_we_do_not_support_are_named():
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "shoulder")
    with pytest.raises(ValueError, match="joint 'shoulder' has unsupported type JointModelSpherical"):
        pc.RobotModel.from_pinocchio(model)
    with pytest.raises(ValueError, match="joint 'root_joint' has unsupported type JointModelFreeFlyer"):
        pc.RobotModel.from_example_robot_data("so100")


def test_trees_are_refused():
    model = pin.Model()
    a = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "a")
    model.addJoint(a, pin.JointModelRZ(), pin.SE3.Identity(), "b")
    model.addJoint(a, pin.JointModelRZ(), pin.SE3.Identity(), "c")
    with pytest.raises(ValueError, match="joint 'c' hangs from joint 'a'.*tree"):
        pc.RobotModel.from_pinocchio(model)


def test_bad_model_data_is_named():
    with pytest.raises(ValueError, match="not a unit line"):
        pc.RobotModel(["j"], ["revolute"], [[0, 0, 2, 0, 0, 0]], [np.eye(8)[0]], [np.eye(6)])
    with pytest.raises(ValueError, match="type 'helical'"):
        pc.RobotModel(["j"], ["helical"], [[0, 0, 1, 0, 0, 0]], [np.eye(8)[0]], [np.eye(6)])
    with pytest.raises(ValueError, match="gravity must be a 3-vector"):
        pc.RobotModel(["j"], ["revolute"], [[0, 0, 1, 0, 0, 0]], [np.eye(8)[0]], [np.eye(6)], gravity=[0, 1])
    one = (["j"], ["revolute"], [[0, 0, 1, 0, 0, 0]], [np.eye(8)[0]], [np.eye(6)])
    with pytest.raises(ValueError, match="armature must be finite non-negative.*joint 0"):
        pc.RobotModel(*one, armature=[-0.1])
    with pytest.raises(ValueError, match=r"upper must be a scalar or have 1 entries"):
        pc.RobotModel(*one, upper=[1.0, 2.0])
    assert np.isposinf(pc.RobotModel(*one, upper=np.inf).upper).all()  # no limit
    with pytest.raises(ValueError, match="robot 'dh_robot' was not built from a Pinocchio model"):
        pc.RobotModel.from_dh([(0, 0, 0.1, 0)], [np.eye(6)]).require_pinocchio()
    with pytest.raises(ValueError, match="unknown example-robot-data robot 'no_such_robot'"):
        pc.RobotModel.from_example_robot_data("no_such_robot")


def test_summary_lists_every_joint_with_pinocchios_type_line_and_mass():
    """One line per joint of a chain with both joint types: its type from Pinocchio's joint
    model, L_i^0 from Pinocchio's world Jacobian at q = 0 ([w; p x w], or [0; v] for a
    prismatic joint) and its mass."""
    import pinocchio as pin

    from pga_casadi.testing.chains import random_chain

    model = random_chain(4, seed=2, prismatic_every=2)
    lines = pc.RobotModel.from_pinocchio(model, name="chain").summary().splitlines()
    assert lines[0] == "robot 'chain', 4 joints, gravity [0.0, 0.0, -9.81]" and len(lines) == 5
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    for j in range(1, model.njoints):
        J = pin.getJointJacobian(model, data, j, pin.WORLD)[:, j - 1]
        kind = "prismatic" if "Prismatic" in model.joints[j].shortname() else "revolute"
        L = " ".join(f"{v:+.4f}" for v in np.r_[J[3:], J[:3]])
        assert lines[j].split() == [str(j), model.names[j], kind, "L0", "=", *f"[{L}]".split(), "m", "=",
                                    f"{model.inertias[j].mass:.4f}", "kg"]


def test_axis_aligned_body_frames_put_unaligned_joint_lines_on_z():
    from pga_casadi.testing.chains import random_chain

    robot = pc.RobotModel.from_pinocchio(random_chain(6, seed=4, prismatic_every=3))
    aligned = robot.with_axis_aligned_body_frames()
    A = aligned.body_lines()
    for i in range(robot.n):
        expected = [0, 0, 0, 0, 0, 1] if robot.is_prismatic(i) else [0, 0, 1, 0, 0, 0]
        assert np.allclose(A[i], expected, atol=1e-12)
    assert np.allclose(aligned.lines, robot.lines)
    # same masses; the inertia about the centre of mass keeps its eigenvalues
    for i in range(robot.n):
        m0, _, I0 = pc.model.mass_properties(robot.inertias[i])
        m1, _, I1 = pc.model.mass_properties(aligned.inertias[i])
        assert m0 == pytest.approx(m1)
        assert np.allclose(np.linalg.eigvalsh(I0), np.linalg.eigvalsh(I1))
    # and the Panda's frames (already on z) are kept as they are
    panda = pc.RobotModel.from_example_robot_data("panda")
    assert np.array_equal(panda.with_axis_aligned_body_frames().home_motors, panda.home_motors)


def test_a_urdf_without_limits_has_no_limits():
    """Pinocchio reads a missing <limit> as 0 and 0: that is no limit, not a locked joint."""
    robot = pc.RobotModel.from_example_robot_data("double_pendulum")
    assert np.all(np.isneginf(robot.lower)) and np.all(np.isposinf(robot.upper))
    assert np.all(np.isposinf(robot.velocity_limit)) and np.all(np.isposinf(robot.effort_limit))


# --- real-URDF hardening: each case against pin.rnea on the same file ------------------------

LINK = """  <link name="{name}"><inertial><origin xyz="{com}" rpy="{irpy}"/><mass value="{mass}"/>
    <inertia ixx="{ixx}" iyy="0.02" izz="0.03" ixy="0.001" ixz="-0.002" iyz="0.003"/></inertial></link>
"""
JOINT = """  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
    <origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{limit}</joint>
"""
REVOLUTE_LIMIT = '<limit lower="-2" upper="2" effort="10" velocity="2"/>'


def chain_urdf(tmp_path, joints, mass="1.0", ixx="0.01", irpy="0 0 0", name="chain"):
    """A serial chain URDF: ``joints`` is a list of (type, axis, rpy) of the joints."""
    links = ["base"] + [f"link{i + 1}" for i in range(len(joints))]
    text = f'<robot name="{name}">\n  <link name="base"/>\n'
    for i, link in enumerate(links[1:]):
        text += LINK.format(name=link, com=f"0.05 {-0.02 * i} 0.1", irpy=irpy,
                            mass=mass if i == 0 else "1.0", ixx=ixx if i == 0 else "0.01")
    for i, (kind, axis, rpy) in enumerate(joints):
        limit = REVOLUTE_LIMIT if kind in ("revolute", "prismatic") else ""
        text += JOINT.format(name=f"j{i + 1}", kind=kind, parent=links[i], child=links[i + 1],
                             xyz=f"0.1 {0.03 * i} 0.2", rpy=rpy, axis=axis, limit=limit)
    path = tmp_path / f"{name}.urdf"
    path.write_text(text + "</robot>\n")
    return str(path)


def rnea_error(robot, model, count=20, seed=0):
    """Largest |tau - pin.rnea| / max(1, |pin.rnea|) over random states."""
    data = model.createData()
    f = pc.inverse_dynamics(robot, order=0)
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(count):
        q, dq, ddq = rng.uniform(-2, 2, size=(3, robot.n))
        ref = pin.rnea(model, data, robot.pinocchio_configuration(q), dq, ddq)
        tau = np.array(f(q, dq, ddq)).ravel()
        worst = max(worst, np.max(np.abs(tau - ref)) / max(1.0, np.max(np.abs(ref))))
    return worst


def test_continuous_joints_about_any_axis_match_pinocchio(tmp_path):
    joints = [("continuous", "0 0 -1", "0 0 0"), ("continuous", "-1 0 0", "0.2 0 0"),
              ("continuous", "0 1 1", "0 0.3 0"), ("revolute", "0 -1 0", "0 0 0")]
    path = chain_urdf(tmp_path, joints)
    robot = pc.RobotModel.from_urdf(path)
    assert robot.n == 4 and robot.pinocchio_model.nq == 7
    assert rnea_error(robot, pin.buildModelFromUrdf(path)) < 1e-13


def test_urdf_rpy_near_pi_is_not_rounded_away(tmp_path):
    """rpy="0 0 3.14159265359" (pi to 12 digits) is 2e-13 rad from pi: a model that snaps it to
    pi disagrees with Pinocchio (which keeps it) by ~1e-13 relative; exact is ~1e-15."""
    joints = [("revolute", "0 0 1", "0 0 3.14159265359"), ("revolute", "1 0 0", "1.5707963268 0 0"),
              ("revolute", "0 1 0", "0 -1.57079632679 3.14159265359"),
              ("continuous", "0 0 1", "3.14159265359 0 0")]
    path = chain_urdf(tmp_path, joints, irpy="0 0 3.14159265359")
    robot = pc.RobotModel.from_urdf(path)
    model = pin.buildModelFromUrdf(path)
    for formulation in ("local", "paper"):
        f = pc.inverse_dynamics(robot, order=0, formulation=formulation)
        data = model.createData()
        rng = np.random.default_rng(3)
        for _ in range(20):
            q, dq, ddq = rng.uniform(-2, 2, size=(3, robot.n))
            ref = pin.rnea(model, data, robot.pinocchio_configuration(q), dq, ddq)
            err = np.max(np.abs(np.array(f(q, dq, ddq)).ravel() - ref))
            assert err < 2e-14 * max(1.0, np.max(np.abs(ref))), (formulation, err)


def test_mimic_tags_on_fixed_joints_are_harmless(tmp_path):
    import example_robot_data as erd

    path = Path(erd.getModelPath("talos_data/robots/talos_left_arm.urdf")) / (
        "talos_data/robots/talos_left_arm.urdf")
    robot = pc.RobotModel.from_urdf(str(path))
    model = pin.buildModelFromUrdf(str(path))
    assert robot.joint_names == [model.names[j] for j in range(1, model.njoints)]
    assert robot.n == 7 and robot.joint_names[-1] == "gripper_left_joint"  # arm 2..7, gripper
    assert rnea_error(robot, model) < 1e-13


@pytest.mark.parametrize("field, value, where", [
    ("mass", "1.3kg", "link 'link1'"), ("ixx", "abc", "link 'link1'"),
    ("irpy", "0 0", "link 'link1'"), ("irpy", "0 0 nan", "link 'link1'"),
])
def test_malformed_inertial_numbers_are_refused(tmp_path, field, value, where):
    path = chain_urdf(tmp_path, [("revolute", "0 0 1", "0 0 0")], **{field: value})
    with pytest.raises(ValueError, match=rf"{where}.*{value}"):
        pc.RobotModel.from_urdf(path)


def test_malformed_joint_numbers_are_refused(tmp_path):
    path = chain_urdf(tmp_path, [("revolute", "0 0 1m", "0 0 0")])
    with pytest.raises(ValueError, match=r"joint 'j1'.*axis.*'0 0 1m'"):
        pc.RobotModel.from_urdf(path)
    path = chain_urdf(tmp_path, [("revolute", "0 0 1", "0 0 pi")])
    with pytest.raises(ValueError, match=r"joint 'j1'.*origin.*rpy"):
        pc.RobotModel.from_urdf(path)
    text = Path(path).read_text().replace("0 0 pi", "0 0 0").replace('upper="2"', 'upper="2rad"')
    Path(path).write_text(text)
    with pytest.raises(ValueError, match=r"joint 'j1'.*limit.*upper.*'2rad'"):
        pc.RobotModel.from_urdf(path)


@pytest.mark.parametrize("gravity", [9.81, [0.0, -9.81], [[0, 0, -9.81]], "down"])
def test_bad_gravity_is_named_with_the_expected_shape(tmp_path, gravity):
    path = chain_urdf(tmp_path, [("revolute", "0 0 1", "0 0 0")])
    for build in (lambda: pc.RobotModel.from_urdf(path, gravity=gravity),
                  lambda: pc.RobotModel.from_example_robot_data("double_pendulum", gravity=gravity)):
        with pytest.raises(ValueError, match=r"gravity must be a 3-vector"):
            build()


def test_ur3_is_a_ur3():
    import example_robot_data as erd

    robot = pc.RobotModel.from_example_robot_data("ur3")
    path = Path(erd.getModelPath("ur_description/urdf/ur3_robot.urdf")) / (
        "ur_description/urdf/ur3_robot.urdf")
    model = pin.buildModelFromUrdf(str(path))  # the UR3's own URDF
    masses = [model.inertias[j].mass for j in range(1, model.njoints)]
    assert np.allclose([robot.inertias[i][0, 3] for i in range(robot.n)], masses)
    assert masses[1] != pytest.approx(pc.RobotModel.from_example_robot_data("ur5").inertias[1][0, 3])
    # the upper arm: the elbow joint's origin in the URDF text (0.24365 m; the UR5's is 0.425 m)
    elbow = [j for j in ET.parse(path).getroot().findall("joint") if j.get("name") == "elbow_joint"]
    upper_arm = np.linalg.norm([float(x) for x in elbow[0].find("origin").get("xyz").split()])
    assert np.linalg.norm(robot.pinocchio_model.jointPlacements[3].translation) == pytest.approx(
        upper_arm, abs=1e-12)
    assert rnea_error(robot, model) < 1e-13
