"""The serial robot in PGA terms: joint lines, home motors, body inertias, gravity.

A :class:`RobotModel` holds, for joints ``i = 1..n`` of a serial chain (base -> tip):

* ``lines[i]``: the joint line ``L_i^0`` in the base frame at the zero configuration (paper
  Sect. 3.1): a unit line ``[d; r x d]`` for a revolute joint, an ideal line ``[0; u]`` (the
  translation direction) for a prismatic joint;
* ``home_motors[i]``: ``M_i^0``, the motor whose motion ``X -> M~ X M`` takes coordinates in the
  body frame of link i to the base frame at the zero configuration (so body coordinates are
  ``X^b = M_i^0 X M_i^0~``, Algorithm 1 line 4); the body frame is where the inertia is given;
* ``inertias[i]``: the 6x6 general inertia ``N_i^b`` of eq. (68) in that body frame, mapping a
  twist ``[w; v]`` to the momentum ``[p; h]`` (linear momentum, angular momentum about the
  body origin);
* ``gravity``: the gravity vector in the base frame;
* ``armature``: per-joint reflected rotor inertia of a rigid drive (Pinocchio's
  ``model.armature``), adding ``armature_i q_i''`` to ``tau_i`` as in ``pin.rnea``. For series
  elastic actuators the rotor sits behind the spring: leave it zero and give the motor inertia
  to ``ocp.SEAParameters`` instead.

Everything is numeric (numpy); the symbolic recursions read it as constants so CasADi folds them.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Mapping, Optional, Sequence, Union

import numpy as np

from . import algebra
from .validation import joint_vector

# Pinocchio joint models we represent, by shortname: (kind, axis or None for "unaligned").
_PIN_JOINTS = {
    "JointModelRX": ("revolute", (1.0, 0.0, 0.0)),
    "JointModelRY": ("revolute", (0.0, 1.0, 0.0)),
    "JointModelRZ": ("revolute", (0.0, 0.0, 1.0)),
    "JointModelRevoluteUnaligned": ("revolute", None),
    "JointModelRUBX": ("revolute", (1.0, 0.0, 0.0)),
    "JointModelRUBY": ("revolute", (0.0, 1.0, 0.0)),
    "JointModelRUBZ": ("revolute", (0.0, 0.0, 1.0)),
    "JointModelRevoluteUnboundedUnaligned": ("revolute", None),
    "JointModelPX": ("prismatic", (1.0, 0.0, 0.0)),
    "JointModelPY": ("prismatic", (0.0, 1.0, 0.0)),
    "JointModelPZ": ("prismatic", (0.0, 0.0, 1.0)),
    "JointModelPrismaticUnaligned": ("prismatic", None),
}

_LOCK_HINT = (
    "lock it with locked_joints=(...) or pass a reduced model "
    "(pinocchio.buildReducedModel); only revolute and prismatic joints of a serial chain are "
    "supported"
)

# Default locked joints of example-robot-data robots (the grippers of the arms).
_DEFAULT_LOCKED = {
    "panda": ("panda_finger_joint1", "panda_finger_joint2"),
    "panda_collision": ("panda_finger_joint1", "panda_finger_joint2"),
}

# example-robot-data names whose loader is another robot's: its ROBOTS table maps "ur3" to the
# UR5 loader (example-robot-data 4.x); the UR3's own loader reads ur_description/urdf/ur3_robot.urdf.
_LOADER_FIXES = {"ur3": "UR3Loader"}


def _example_robot_loader(name: str):
    """example-robot-data's loader class of ``name`` (with :data:`_LOADER_FIXES`), or None for
    a name it does not know."""
    from example_robot_data import robots_loader

    if name in _LOADER_FIXES:
        return getattr(robots_loader, _LOADER_FIXES[name])
    return robots_loader.ROBOTS.get(name)


def _example_robot_model(name: str) -> "pinocchio.Model | None":  # noqa: F821 (imported lazily)
    """The Pinocchio model of example-robot-data's robot ``name`` read from its URDF alone, or
    None where its loader does more than read the URDF (its own ``__init__``, an SDF, rotor
    parameters from the SRDF) or the name is unknown.

    example-robot-data's ``load`` also builds the visual and collision geometry (meshes: 0.7 s
    for the Panda), which the dynamics do not use; the kinematic tree and the inertias are
    what ``pinocchio.buildModelFromUrdf`` reads, the same as its wrapper's model. Robots on a
    free flyer stay with the wrapper, which also bounds the free flyer's coordinates.
    """
    import pinocchio as pin
    from example_robot_data.utils import RobotLoader, getModelPath

    loader = _example_robot_loader(name)
    if (loader is None or loader.__init__ is not RobotLoader.__init__ or not loader.urdf_filename
            or loader.sdf_filename or loader.has_rotor_parameters or loader.free_flyer):
        return None
    relative = "/".join((loader.path, loader.urdf_subpath, loader.urdf_filename))
    root = loader.model_path if loader.model_path is not None else getModelPath(relative)
    return pin.buildModelFromUrdf(f"{root}/{relative}")


# Entries within a few rounding errors of 0 or +-1 are snapped, so that CasADi sees exact zeros
# and ones (cos(pi/2) = 6e-17 would otherwise cost a multiplication in every expression it
# touches). Only rounding is snapped: a URDF's rpy="0 0 3.14159265359" is 2e-13 rad from pi, a
# real (if unintended) angle that Pinocchio keeps, and so do we.
SNAP_ULPS = 16


def snap_tolerance(x) -> float:
    """``SNAP_ULPS`` rounding errors of the largest entry of ``x`` (at least of 1)."""
    x = np.asarray(x, dtype=float)
    return SNAP_ULPS * np.finfo(float).eps * max(1.0, float(np.max(np.abs(x), initial=0.0)))


def snap(x: np.ndarray) -> np.ndarray:
    """Round entries within :func:`snap_tolerance` of 0, 1 or -1 to exactly that value."""
    x = np.array(x, dtype=float)
    tol = snap_tolerance(x)
    for target in (0.0, 1.0, -1.0):
        x[np.abs(x - target) <= tol] = target
    return x


def spatial_inertia(mass: float, com, inertia_com) -> np.ndarray:
    """General inertia ``N`` of eq. (68) from mass, centre of mass ``c`` and the 3x3 inertia
    about the centre of mass (all in the body frame).

    ``N = [[m [c]^T, m I3], [J_O, m [c]]]`` with ``J_O = I_c + m [c]^T [c]`` the inertia about
    the body origin: ``N [w; v] = [m (v - c x w); J_O w + m c x v]``.
    """
    c = np.asarray(com, dtype=float).reshape(3)
    Ic = np.asarray(inertia_com, dtype=float).reshape(3, 3)
    if mass < 0:
        raise ValueError(f"mass must be non-negative, got {mass}")
    cx = np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])
    J0 = Ic + mass * cx.T @ cx
    return np.block([[mass * cx.T, mass * np.eye(3)], [J0, mass * cx]])


def _se3_matrix(R, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t).reshape(3)
    return T


def _motor_of(T: np.ndarray) -> np.ndarray:
    return snap(algebra.motor_from_rotation_translation(T[:3, :3], T[:3, 3]))


def gravity_vector(gravity) -> np.ndarray:
    """``gravity`` as a finite 3-vector (m/s^2, base frame).

    Raises
    ------
    ValueError
        naming ``gravity`` and the expected shape (3,) if it is not three finite numbers.
    """
    try:
        g = np.array(gravity, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"gravity must be a 3-vector (m/s^2, base frame), got {gravity!r}") from exc
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ValueError(
            f"gravity must be a 3-vector of finite numbers (m/s^2, base frame), shape (3,); "
            f"got {gravity!r} of shape {g.shape}"
        )
    return g


# The numeric attributes of a URDF we check ourselves: urdfdom reports a malformed one on stderr
# and reads 0 (or refuses the whole file without saying where).
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_URDF_NUMBERS = {
    "link": {"inertial/origin": {"xyz": 3, "rpy": 3}, "inertial/mass": {"value": 1},
             "inertial/inertia": {k: 1 for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}},
    "joint": {"origin": {"xyz": 3, "rpy": 3}, "axis": {"xyz": 3},
              "limit": {k: 1 for k in ("lower", "upper", "effort", "velocity")}},
}


def _check_urdf_numbers(root, path) -> None:
    """Raise ValueError naming the link or joint, the element and the attribute of the first
    numeric URDF attribute that is not a (finite, plain decimal) number or has the wrong count."""
    for tag, elements in _URDF_NUMBERS.items():
        for item in root.findall(tag):
            for where, attributes in elements.items():
                for element in item.findall(where):
                    for attribute, count in attributes.items():
                        text = element.get(attribute)
                        if text is None:
                            continue
                        words = text.split()
                        if len(words) != count or not all(_NUMBER.fullmatch(w) for w in words):
                            what = "a number" if count == 1 else f"{count} numbers"
                            raise ValueError(
                                f"URDF '{path}': {tag} '{item.get('name')}': <{where}> "
                                f"{attribute}={text!r} is not {what}"
                            )


@dataclass
class RobotModel:
    """Serial robot with revolute and prismatic joints (see the module docstring).

    Build it with :meth:`from_urdf`, :meth:`from_pinocchio`, :meth:`from_example_robot_data`,
    :meth:`from_dh`, or directly from the PGA data below (``n`` joints, base to tip). Every
    array is checked and copied as float; motion is ``X -> M~ X M``.

    Parameters
    ----------
    joint_names : list of str
        Names of the n joints.
    joint_types : list of str
        ``"revolute"`` or ``"prismatic"`` per joint.
    lines : array_like
        Joint lines ``L_i^0`` in the base frame at q = 0, shape (n, 6): unit lines
        ``[d; r x d]`` (revolute), ideal lines ``[0; u]`` with ``|u| = 1`` (prismatic).
    home_motors : array_like
        ``M_i^0``, shape (n, 8): body frame of link i to the base frame at q = 0.
    inertias : array_like
        General inertias ``N_i^b`` (eq. 68) in the body frames, shape (n, 6, 6), kg, kg m,
        kg m^2.
    gravity : array_like
        Gravity vector, shape (3,), m/s^2, base frame (default ``[0, 0, -9.81]``).
    lower, upper : array_like, optional
        Position limits, shape (n,) or a scalar, rad or m; ``-inf``/``+inf`` for none.
    velocity_limit, effort_limit : array_like, optional
        Positive limits, shape (n,) or a scalar: rad/s or m/s; N m or N.
    armature : array_like, optional
        Reflected rotor inertia of a rigid drive, shape (n,), kg m^2 (default 0).
    name : str
        Name of the robot, in messages and exports.
    pinocchio_model : pinocchio.Model, optional
        The model it was built from (for :meth:`pinocchio_configuration` and the references).

    Raises
    ------
    ValueError
        Naming the joint or argument: no joints, a type other than revolute/prismatic, a line
        that is not unit (revolute) or ideal (prismatic), a limit or armature of the wrong size
        or sign, a gravity that is not a 3-vector.
    """

    joint_names: list
    joint_types: list  # "revolute" or "prismatic"
    lines: np.ndarray  # (n, 6) L_i^0
    home_motors: np.ndarray  # (n, 8) M_i^0
    inertias: np.ndarray  # (n, 6, 6) N_i^b
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    lower: Optional[np.ndarray] = None  # position limits (rad or m), or None
    upper: Optional[np.ndarray] = None
    velocity_limit: Optional[np.ndarray] = None
    effort_limit: Optional[np.ndarray] = None
    armature: Optional[np.ndarray] = None
    name: str = "robot"
    pinocchio_model: object = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        n = len(self.joint_names)
        self.joint_names = list(self.joint_names)
        self.joint_types = list(self.joint_types)
        self.lines = snap(np.asarray(self.lines, dtype=float).reshape(n, 6))
        self.home_motors = snap(np.asarray(self.home_motors, dtype=float).reshape(n, 8))
        self.inertias = np.asarray(self.inertias, dtype=float).reshape(n, 6, 6)
        self.gravity = gravity_vector(self.gravity)
        if n == 0:
            raise ValueError("a robot needs at least one joint")
        if len(self.joint_types) != n:
            raise ValueError(f"joint_types has {len(self.joint_types)} entries for {n} joints")
        for i, (name, kind) in enumerate(zip(self.joint_names, self.joint_types)):
            if kind not in ("revolute", "prismatic"):
                raise ValueError(f"joint '{name}' has type '{kind}'; use 'revolute' or 'prismatic'")
            d, m = self.lines[i, :3], self.lines[i, 3:]
            if kind == "revolute" and not (
                abs(np.linalg.norm(d) - 1) < 1e-9 and abs(d @ m) < 1e-9
            ):
                raise ValueError(f"line of revolute joint '{name}' is not a unit line: {self.lines[i]}")
            if kind == "prismatic" and not (
                np.linalg.norm(d) < 1e-12 and abs(np.linalg.norm(m) - 1) < 1e-9
            ):
                raise ValueError(
                    f"line of prismatic joint '{name}' must be an ideal line [0; u], |u| = 1: "
                    f"{self.lines[i]}"
                )
        self.armature = joint_vector(0.0 if self.armature is None else self.armature, n,
                                     "armature", sign="nonnegative")
        for name in ("lower", "upper"):  # -inf / +inf: no limit
            setattr(self, name, joint_vector(getattr(self, name), n, name, allow_none=True,
                                             allow_infinite=True))
        for name in ("velocity_limit", "effort_limit"):
            setattr(self, name, joint_vector(getattr(self, name), n, name, sign="positive",
                                             allow_none=True, allow_infinite=True))

    # --- sizes and derived constants ----------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    def is_prismatic(self, i: int) -> bool:
        """Whether joint ``i`` is prismatic.

        Parameters
        ----------
        i : int
            Joint index, 0-based.

        Returns
        -------
        bool
            True for a prismatic joint, False for a revolute one.
        """
        return self.joint_types[i] == "prismatic"

    def body_lines(self) -> np.ndarray:
        """Joint lines in their own body frames, ``A_i = M_i^0 L_i^0 M_i^0~`` (constant).

        Returns
        -------
        numpy.ndarray
            Shape (n, 6), row i the line of joint i in link i's body frame.
        """
        return np.array(
            [
                snap(_flat(algebra.sandwich(algebra.reverse(self.home_motors[i]), self.lines[i])))
                for i in range(self.n)
            ]
        )

    def parent_motors(self) -> np.ndarray:
        """``C_i = M_i^0 M_{i-1}^0~``: body i-1 coordinates to body i coordinates at q = 0.

        ``X^(i) = C_i X^(i-1) C_i~``; body 0 is the base.

        Returns
        -------
        numpy.ndarray
            Shape (n, 8), row i the motor ``C_i``.
        """
        out = []
        prev = np.array([1.0, 0, 0, 0, 0, 0, 0, 0])
        for i in range(self.n):
            out.append(snap(_flat(algebra.motor_product(self.home_motors[i], algebra.reverse(prev)))))
            prev = self.home_motors[i]
        return np.array(out)

    def with_axis_aligned_body_frames(self) -> RobotModel:
        """The same robot with each body frame turned (and moved along its joint line) so that
        the joint line is an axis of the body frame.

        A joint line already along a body axis (``±e23, ±e31, ±e12`` through the origin, or an
        ideal line along an axis) keeps its frame; any other is made ``e12``, the z axis, by the
        rotation taking z to its direction and the origin moved to the line's point closest to
        the old origin. Only the coordinates in which the inertias are given change: joint lines,
        torques and every time derivative are the same. The body-frame recursion of
        :func:`pga_casadi.inverse_dynamics` uses this, so a bracket or a sandwich by the joint
        motor touches two entries of a 6-vector instead of six.

        Returns
        -------
        RobotModel
            A new model (this one is not changed).
        """
        body = self.body_lines()
        motors, inertias = [], []
        for i in range(self.n):
            A = body[i]
            prismatic = self.is_prismatic(i)
            d = A[3:] if prismatic else A[:3]
            point = np.zeros(3) if prismatic else np.cross(A[:3], A[3:])
            if np.count_nonzero(d) == 1 and not np.any(point):
                motors.append(self.home_motors[i])
                inertias.append(self.inertias[i])
                continue
            R = snap(_rotation_from_z(d))  # new body axes in old body coordinates
            R0, t0 = algebra.motor_rotation_translation(self.home_motors[i])
            R0, t0 = np.array(R0, dtype=float), np.array(t0, dtype=float).reshape(3)
            motors.append(_motor_of(_se3_matrix(R0 @ R, R0 @ point + t0)))
            mass, com, I_c = mass_properties(self.inertias[i])
            inertias.append(spatial_inertia(mass, R.T @ (com - point), R.T @ I_c @ R))
        return RobotModel(
            self.joint_names, self.joint_types, self.lines, motors, inertias, gravity=self.gravity,
            lower=self.lower, upper=self.upper, velocity_limit=self.velocity_limit,
            effort_limit=self.effort_limit, armature=self.armature, name=self.name,
            pinocchio_model=self.pinocchio_model,
        )

    def pinocchio_configuration(self, q) -> np.ndarray:
        """Pinocchio configuration vector of the joint positions ``q``.

        Angles of continuous joints become (cos, sin).

        Parameters
        ----------
        q : array_like
            Joint positions, shape (n,), rad or m.

        Returns
        -------
        numpy.ndarray
            Shape (model.nq,) of the Pinocchio model.

        Raises
        ------
        ValueError
            If the robot was not built from Pinocchio, or ``q`` is not n finite numbers.
        """
        model = self.require_pinocchio()
        q = joint_vector(q, self.n, "q")
        out = np.zeros(model.nq)
        for i in range(self.n):
            joint = model.joints[i + 1]
            if joint.nq == 2:
                out[joint.idx_q : joint.idx_q + 2] = (math.cos(q[i]), math.sin(q[i]))
            else:
                out[joint.idx_q] = q[i]
        return out

    def frame_placement(self, name: str, argument: str = "frame") -> tuple[int, np.ndarray, np.ndarray]:
        """The link that carries frame ``name`` and the frame's pose in that link's body frame.

        Parameters
        ----------
        name : str
            A joint name (the joint's own frame) or a frame of the Pinocchio model.
        argument : str
            The caller's argument name, for the error messages.

        Returns
        -------
        link : int
            The link, 0-based.
        R, t : numpy.ndarray
            Shapes (3, 3) and (3,): ``x_link = R x_frame + t``.

        Raises
        ------
        ValueError
            Naming the frame if it is not a string, not a frame of the robot (listing its
            frames), or fixed to the base (it does not move).
        """
        if not isinstance(name, str):
            raise ValueError(f"{argument} must be a frame name, got {name!r}")
        if name in self.joint_names:
            return self.joint_names.index(name), np.eye(3), np.zeros(3)
        model = self.pinocchio_model
        if model is None or not model.existFrame(name):
            known = list(self.joint_names) if model is None else [f.name for f in model.frames]
            raise ValueError(f"{argument} '{name}' is not a frame of robot '{self.name}'; its "
                             f"frames are {known}")
        placed = model.frames[model.getFrameId(name)]
        joint = int(placed.parentJoint)
        if joint == 0:
            raise ValueError(f"{argument} '{name}' is fixed to the base of robot '{self.name}': "
                             "it does not move")
        # from_pinocchio: Pinocchio joint j is our joint j - 1, body frame = joint frame
        return joint - 1, np.array(placed.placement.rotation), np.array(placed.placement.translation)

    def require_pinocchio(self):
        """The ``pinocchio.Model`` this robot was built from.

        Returns
        -------
        pinocchio.Model
            The model given to (or loaded by) the constructor.

        Raises
        ------
        ValueError
            Naming the robot if it was not built from Pinocchio (:meth:`from_dh`, or directly).
        """
        if self.pinocchio_model is None:
            raise ValueError(f"robot '{self.name}' was not built from a Pinocchio model")
        return self.pinocchio_model

    # Deprecated private spelling, kept while ocp/ still calls it.
    _require_pinocchio = require_pinocchio

    def summary(self) -> str:
        """A table of the joints: name, type, L_i^0, mass.

        Returns
        -------
        str
            One header line and one line per joint.
        """
        rows = [f"robot '{self.name}', {self.n} joints, gravity {self.gravity.tolist()}"]
        for i in range(self.n):
            L = " ".join(f"{v:+.4f}" for v in self.lines[i])
            rows.append(
                f"{i + 1:3d} {self.joint_names[i]:28s} {self.joint_types[i]:9s} "
                f"L0 = [{L}]  m = {self.inertias[i][0, 3]:.4f} kg"
            )
        return "\n".join(rows)

    # --- constructors -------------------------------------------------------------------------

    @classmethod
    def from_pinocchio(cls, model, gravity=None, name: Optional[str] = None) -> "RobotModel":
        """From a ``pinocchio.Model`` of a serial chain of revolute/prismatic joints.

        Continuous joints (Pinocchio's (cos, sin) representation, nq = 2) are one angle here.
        Fixed joints are already merged by Pinocchio; lock others with
        ``pinocchio.buildReducedModel`` or use :meth:`from_urdf` with ``locked_joints``.
        The body frame of each link is its joint frame, where Pinocchio gives the inertia.

        Parameters
        ----------
        model : pinocchio.Model
            A serial chain.
        gravity : array_like, optional
            Gravity, shape (3,), m/s^2, base frame; default the model's ``gravity.linear``.
        name : str, optional
            Default the model's name.

        Returns
        -------
        RobotModel
            With the model's limits and armature.

        Raises
        ------
        ValueError
            Naming a joint of an unsupported type, or if the model has no joints or is a tree.
        """
        names, kinds, lines, motors, inertias = [], [], [], [], []
        lower, upper, vel, eff = [], [], [], []
        placement = np.eye(4)
        for j in range(1, model.njoints):
            joint = model.joints[j]
            jname = model.names[j]
            short = joint.shortname()
            if short not in _PIN_JOINTS:
                raise ValueError(f"joint '{jname}' has unsupported type {short}; {_LOCK_HINT}")
            if model.parents[j] != j - 1:
                raise ValueError(
                    f"joint '{jname}' hangs from joint '{model.names[model.parents[j]]}', not from "
                    f"the previous joint: the model is a tree, not a serial chain; {_LOCK_HINT}"
                )
            kind, axis = _PIN_JOINTS[short]
            axis = _pinocchio_axis(joint, kind) if axis is None else np.asarray(axis)
            M = model.jointPlacements[j]
            placement = placement @ _se3_matrix(M.rotation, M.translation)
            R, t = placement[:3, :3], placement[:3, 3]
            direction = R @ axis
            if kind == "revolute":
                line = algebra.line_from_point_direction(t, direction)
            else:
                line = np.concatenate([np.zeros(3), direction])
            inertia = model.inertias[j]
            names.append(jname)
            kinds.append(kind)
            lines.append(line)
            motors.append(_motor_of(placement))
            inertias.append(spatial_inertia(inertia.mass, inertia.lever, inertia.inertia))
            lo, up = -np.inf, np.inf
            if joint.nq == 1:
                lo, up = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
                if lo == up:  # a URDF without <limit>: Pinocchio reads 0 and 0, i.e. no limit
                    lo, up = -np.inf, np.inf
            lower.append(lo)
            upper.append(up)
            # a zero velocity or effort limit is no limit (URDF without one), not a locked joint
            vel.append(model.velocityLimit[joint.idx_v] or np.inf)
            eff.append(model.effortLimit[joint.idx_v] or np.inf)
        if not names:
            raise ValueError("the Pinocchio model has no joints")
        g = np.asarray(model.gravity.linear).copy() if gravity is None else gravity
        return cls(
            names, kinds, lines, motors, inertias, gravity=g, lower=lower, upper=upper,
            velocity_limit=vel, effort_limit=eff, armature=np.asarray(model.armature).copy(),
            name=name or model.name or "robot",
            pinocchio_model=model,
        )

    @classmethod
    def from_urdf(
        cls,
        path: str,
        locked_joints: Union[Sequence[str], Mapping[str, float]] = (),
        gravity=(0.0, 0.0, -9.81),
    ) -> "RobotModel":
        """From a URDF file.

        Fixed joints merge into their parent body (Pinocchio does this); ``locked_joints`` are
        fixed too, at 0 or the given position. Floating, planar and mimic joints must be locked.

        Parameters
        ----------
        path : str
            The URDF file.
        locked_joints : sequence of str or mapping of str to float
            Joints to fix: names (locked at 0), or ``{name: position}`` (rad or m).
        gravity : array_like
            Gravity vector, shape (3,), m/s^2, in the base frame.

        Returns
        -------
        RobotModel
            With the URDF's limits, and the reduced Pinocchio model as ``pinocchio_model``.

        Raises
        ------
        ValueError
            If the file cannot be read, or naming a joint of an unsupported type (floating,
            planar, spherical, mimic) or a chain that is not serial.
        """
        import pinocchio as pin

        try:
            root = ET.parse(path).getroot()
        except (OSError, ET.ParseError) as exc:
            raise ValueError(f"cannot read URDF '{path}': {exc}") from exc
        gravity = gravity_vector(gravity)
        locked = _locked_mapping(locked_joints)
        _check_urdf_numbers(root, path)
        for joint in root.findall("joint"):  # direct children: <transmission> has <joint> too
            jname, jtype = joint.get("name"), joint.get("type")
            if jname in locked:
                continue
            if jtype in ("floating", "planar"):
                raise ValueError(f"joint '{jname}' has unsupported type '{jtype}'; {_LOCK_HINT}")
            # a mimic tag on a fixed joint couples nothing (Pinocchio ignores it): harmless
            if joint.find("mimic") is not None and jtype != "fixed":
                raise ValueError(
                    f"joint '{jname}' (type '{jtype}') is a mimic joint, which is not supported; "
                    f"{_LOCK_HINT}"
                )
        model = pin.buildModelFromUrdf(str(path))
        model = _reduce(model, locked)
        model.gravity.linear = gravity
        return cls.from_pinocchio(model, name=model.name)

    @classmethod
    def from_example_robot_data(
        cls,
        name: str,
        locked_joints: Optional[Union[Sequence[str], Mapping[str, float]]] = None,
        gravity=(0.0, 0.0, -9.81),
    ) -> "RobotModel":
        """A robot of the ``example-robot-data`` collection, e.g. ``"panda"``, ``"ur5"``.

        Parameters
        ----------
        name : str
            The collection's robot name.
        locked_joints : sequence of str or mapping of str to float, optional
            As :meth:`from_urdf`; ``None`` locks the default joints (the two fingers of
            ``"panda"``).
        gravity : array_like
            Gravity vector, shape (3,), m/s^2, in the base frame.

        Returns
        -------
        RobotModel
            Named ``name``, with its Pinocchio model.

        Raises
        ------
        ValueError
            For an unknown robot, or as :meth:`from_pinocchio`.
        """
        from example_robot_data import robots_loader

        gravity = gravity_vector(gravity)
        if locked_joints is None:
            locked_joints = _DEFAULT_LOCKED.get(name, ())
        model = _example_robot_model(name)
        if model is None:
            loader = _example_robot_loader(name)
            if loader is None:
                raise ValueError(f"unknown example-robot-data robot '{name}'; known: "
                                 f"{', '.join(sorted(robots_loader.ROBOTS))}")
            model = loader().robot.model  # a loader that does more: through its wrapper
        model = _reduce(model, _locked_mapping(locked_joints))
        model.gravity.linear = gravity
        return cls.from_pinocchio(model, name=name)

    @classmethod
    def from_dh(
        cls,
        dh: Sequence[Sequence[float]],
        inertias: Sequence,
        joint_types: Optional[Sequence[str]] = None,
        joint_names: Optional[Sequence[str]] = None,
        gravity=(0.0, 0.0, -9.81),
        name: str = "dh_robot",
    ) -> "RobotModel":
        """From modified Denavit-Hartenberg parameters (Craig's convention, as the paper's Fig. 1(b)).

        Row i is ``(a_{i-1}, alpha_{i-1}, d_i, theta_i)`` with ``theta_i`` the offset of a
        revolute joint's angle (``d_i`` that of a prismatic joint). The joint axis is the z axis of
        frame i, which is also the body frame of link i:
        ``T_{i-1,i} = RotX(alpha) TransX(a) RotZ(theta) TransZ(d)``, and
        ``M_i^0 = prod exp(alpha/2 e23 + a/2 e01) exp(theta/2 e12 + d/2 e03)`` (eq. 99).

        Parameters
        ----------
        dh : array_like
            Shape (n, 4): ``(a [m], alpha [rad], d [m], theta [rad])`` per row.
        inertias : sequence
            Per link, a 6x6 general inertia (eq. 68) or a tuple ``(mass [kg], com (3,) [m],
            inertia_about_com (3, 3) [kg m^2])`` in frame i.
        joint_types : sequence of str, optional
            ``"revolute"`` (default) or ``"prismatic"`` per joint.
        joint_names : sequence of str, optional
            Default ``joint1 ... jointn``.
        gravity : array_like
            Gravity vector, shape (3,), m/s^2, in the base frame.
        name : str
            Name of the robot.

        Returns
        -------
        RobotModel
            Without a Pinocchio model.

        Raises
        ------
        ValueError
            If ``dh`` is not (n, 4), ``inertias`` has not n entries, or a mass is negative.
        """
        dh = np.asarray(dh, dtype=float)
        if dh.ndim != 2 or dh.shape[1] != 4:
            raise ValueError(f"dh must be an (n, 4) table of (a, alpha, d, theta), got {dh.shape}")
        n = dh.shape[0]
        joint_types = list(joint_types or ["revolute"] * n)
        joint_names = list(joint_names or [f"joint{i + 1}" for i in range(n)])
        if len(inertias) != n:
            raise ValueError(f"inertias has {len(inertias)} entries for {n} DH rows")
        motors, lines, N = [], [], []
        M = np.array([1.0, 0, 0, 0, 0, 0, 0, 0])
        for i, (a, alpha, d, theta) in enumerate(dh):
            # sandwich(A B, X) applies A first: TransZ/RotZ first, then RotX/TransX, then the
            # frames before (x_base = T_01 ... T_{i-1,i} x_i).
            step = algebra.motor_product(
                algebra.exp_bivector([0, 0, theta / 2, 0, 0, d / 2]),
                algebra.exp_bivector([alpha / 2, 0, 0, a / 2, 0, 0]),
            )
            M = snap(_flat(algebra.motor_product(step, M)))
            axis = [0, 0, 1, 0, 0, 0] if joint_types[i] == "revolute" else [0, 0, 0, 0, 0, 1]
            motors.append(M)
            lines.append(_flat(algebra.sandwich(M, axis)))
            inertia = inertias[i]
            if isinstance(inertia, (tuple, list)) and len(inertia) == 3:
                inertia = spatial_inertia(*inertia)
            N.append(np.asarray(inertia, dtype=float).reshape(6, 6))
        return cls(joint_names, joint_types, lines, motors, N, gravity=gravity, name=name)


def _pinocchio_axis(joint, kind: str) -> np.ndarray:
    """Unit axis, in the joint frame, of a Pinocchio revolute or prismatic joint of any type.

    Read from the joint's motion subspace ``S = [v; w]`` (Pinocchio's order): ``w`` is the axis of
    a revolute joint, ``v`` that of a prismatic one. Not every joint class exposes ``axis``
    (``JointModelRevoluteUnboundedUnaligned`` does not), but every one computes ``S``; it is
    constant for these joints, so the neutral configuration serves.
    """
    data = joint.createData()
    q = np.zeros(joint.idx_q + joint.nq)
    q[joint.idx_q : joint.idx_q + joint.nq] = [1.0, 0.0] if joint.nq == 2 else [0.0]
    joint.calc(data, q)
    S = np.asarray(data.S, dtype=float).reshape(6)
    axis = S[3:] if kind == "revolute" else S[:3]
    return axis / np.linalg.norm(axis)


def _rotation_from_z(d) -> np.ndarray:
    """A rotation matrix whose third column is the unit vector ``d`` (Rodrigues, z -> d)."""
    d = np.asarray(d, dtype=float) / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s, c = np.linalg.norm(axis), float(z @ d)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


def mass_properties(N) -> tuple:
    """Mass, centre of mass and 3x3 inertia about the centre of mass of a general inertia
    (eq. 68), the inverse of :func:`spatial_inertia`."""
    N = np.asarray(N, dtype=float).reshape(6, 6)
    mass = float(N[0, 3])
    if mass > 0:
        cx = -N[0:3, 0:3] / mass  # N[0:3, 0:3] = m [c]^T
        com = np.array([cx[2, 1], cx[0, 2], cx[1, 0]])
        I_c = N[3:6, 0:3] - mass * cx.T @ cx
    else:
        com, I_c = np.zeros(3), N[3:6, 0:3]
    return mass, com, I_c


def _flat(x) -> np.ndarray:
    """A numeric vector of a numpy array, list or casadi.DM (the algebra returns DM)."""
    return np.array(x, dtype=float).reshape(-1)


def _locked_mapping(locked) -> dict:
    if isinstance(locked, Mapping):
        return {str(k): float(v) for k, v in locked.items()}
    if isinstance(locked, str):
        locked = (locked,)
    return {str(k): None for k in locked}


def _reduce(model, locked: dict):
    """Lock the named joints (at their given value, else the neutral position)."""
    import pinocchio as pin

    if not locked:
        return model
    unknown = [name for name in locked if not model.existJointName(name)]
    if unknown:
        raise ValueError(
            f"locked_joints names unknown joint(s) {unknown}; the model's joints are "
            f"{[model.names[j] for j in range(1, model.njoints)]}"
        )
    q_ref = pin.neutral(model)
    ids = []
    for name, value in locked.items():
        jid = model.getJointId(name)
        ids.append(jid)
        if value is not None:
            joint = model.joints[jid]
            if joint.nq == 1:
                q_ref[joint.idx_q] = value
            elif joint.nq == 2:
                q_ref[joint.idx_q : joint.idx_q + 2] = (math.cos(value), math.sin(value))
            else:
                raise ValueError(f"locked joint '{name}' has {joint.nq} coordinates; lock it at neutral")
    return pin.buildReducedModel(model, sorted(ids), q_ref)
