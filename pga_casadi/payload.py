"""A payload: a rigid body fixed to a frame of the robot, and its conversions.

:class:`Payload` (mass m [kg], centre of mass c [m] and rotational inertia I_c about c
[kg m^2], both in the axes of its frame) is the one form of a payload: it converts to the 10
inertial parameters of :mod:`pga_casadi.parameters` (Pinocchio's convention, about the frame
origin: ``[m, m c, I_c - m [c]x^2]``; :meth:`Payload.parameters`, and back with
:meth:`Payload.from_parameters`), to a :class:`~pga_casadi.RobotModel` carrying it
(:meth:`Payload.attach`, the constants folded into the link that carries the frame) and to a
Pinocchio model with the body appended to that joint (:meth:`Payload.attach_pinocchio`), for a
plant to simulate.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .model import RobotModel
from .parameters import (
    check_physical,
    general_inertia,
    inertial_parameters,
    payload_attachment,
    payload_parameters,
    split_parameters,
)


def _finite(value, shape: tuple, name: str) -> np.ndarray:
    try:
        x = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers of shape {shape}, got {value!r}") from None
    if x.size != int(np.prod(shape)):
        raise ValueError(f"{name} must have shape {shape}, got shape {x.shape}")
    x = x.reshape(shape)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite, got {x.tolist()}")
    return x


@dataclass(frozen=True, eq=False)
class Payload:
    """A rigid body fixed to ``frame`` (default a point mass at the frame origin).

    Parameters
    ----------
    mass : float
        Mass [kg], >= 0.
    centre : (3,) array_like
        Centre of mass [m] in the axes of ``frame``.
    inertia : (3, 3) array_like
        Rotational inertia about the centre of mass [kg m^2], in the axes of ``frame``.
    frame : str, optional
        A frame of the robot's Pinocchio model or a joint name; None is the last link's body
        frame (its joint frame).

    Raises
    ------
    ValueError
        Naming the argument: a negative or non-finite mass, a centre that is not 3 finite
        numbers, an inertia that is not the symmetric 3x3 matrix of a rigid body (positive
        semidefinite, principal moments obeying the triangle inequality), a frame that is
        not a name. A frame the robot does not have is refused when the payload is attached.
    """

    mass: float
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    frame: str | None = None

    def __post_init__(self):
        if isinstance(self.mass, bool) or not isinstance(self.mass, (int, float, np.number)):
            raise ValueError(f"payload mass must be a number [kg], got {self.mass!r}")
        if not (np.isfinite(self.mass) and self.mass >= 0):
            raise ValueError(f"payload mass must be a non-negative finite number [kg], got {self.mass!r}")
        centre = _finite(self.centre, (3,), "payload centre")
        inertia = _finite(self.inertia, (3, 3), "payload inertia")
        if not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(inertia).max())):
            raise ValueError(f"payload inertia must be symmetric, got {inertia.tolist()}")
        if self.frame is not None and not isinstance(self.frame, str):
            raise ValueError(f"payload frame must be a frame name or None, got {self.frame!r}")
        object.__setattr__(self, "mass", float(self.mass))
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "inertia", 0.5 * (inertia + inertia.T))
        self.parameters()  # a rigid body, or ValueError

    def __eq__(self, other) -> bool:
        return (isinstance(other, Payload) and self.mass == other.mass and self.frame == other.frame
                and np.array_equal(self.centre, other.centre) and np.array_equal(self.inertia, other.inertia))

    __hash__ = None  # holds arrays

    @classmethod
    def from_parameters(cls, parameters, frame: str | None = None) -> Payload:
        """The payload of 10 inertial parameters in ``frame``, the inverse of :meth:`parameters`.

        Parameters
        ----------
        parameters : (10,) array_like
            ``[m, m c, I about the frame origin]`` [kg, kg m, kg m^2].
        frame : str, optional
            As the constructor's.

        Returns
        -------
        Payload

        Raises
        ------
        ValueError
            If the parameters are not those of a rigid body (:func:`check_physical`).
        """
        pi = check_physical(parameters, "payload")
        m, mc, I = split_parameters(pi)
        if m == 0:
            return cls(0.0, frame=frame)
        c = np.array(mc, dtype=float) / m
        I_c = np.array(I, dtype=float) + m * (np.outer(c, c) - (c @ c) * np.eye(3))  # I_O = I_c - m [c]x^2
        I_c[np.abs(I_c) < 1e-14 * max(1.0, np.abs(I_c).max())] = 0.0  # a point mass: exactly 0
        return cls(m, c, I_c, frame)

    def parameters(self) -> np.ndarray:
        """The 10 inertial parameters in ``frame``: ``[m, m c_x, m c_y, m c_z, I_xx, I_xy,
        I_yy, I_xz, I_yz, I_zz]`` with I about the frame origin (Pinocchio's
        ``Inertia.toDynamicParameters`` order).

        Returns
        -------
        numpy.ndarray
            Shape (10,).
        """
        return payload_parameters(self.mass, self.centre, self.inertia)

    def attach(self, robot: RobotModel) -> RobotModel:
        """A copy of ``robot`` carrying this body on the link of ``frame``.

        The body's 10 parameters, moved to that link's body frame
        (:func:`pga_casadi.parameters.payload_attachment`), are added to the link's
        (:func:`pga_casadi.parameters.general_inertia`), so they fold into the generated code
        like the robot's own constants; the robot's Pinocchio model, if it has one, gets the
        same body appended (:meth:`attach_pinocchio`). A massless payload is no payload: its
        frame is checked and ``robot`` itself is returned.

        Parameters
        ----------
        robot : RobotModel
            The robot; it is not modified.

        Returns
        -------
        RobotModel
            The robot with the payload.

        Raises
        ------
        ValueError
            Naming the frame if the robot has no such frame or it is on the fixed base.
        """
        i, T = payload_attachment(robot, self.frame, "payload frame")
        if self.mass == 0.0:
            return robot
        inertias = np.array(robot.inertias, copy=True)
        inertias[i] = general_inertia(inertial_parameters(inertias[i]) + T @ self.parameters())
        model = None if robot.pinocchio_model is None else self.attach_pinocchio(robot.pinocchio_model)
        return replace(robot, inertias=inertias, pinocchio_model=model)

    def attach_pinocchio(self, model):
        """A copy of the Pinocchio ``model`` with this body appended to the joint that carries
        ``frame`` (``Model.appendBodyToJoint`` at the frame's placement): a joint name is that
        joint's frame, None the last joint's.

        Parameters
        ----------
        model : pinocchio.Model
            The model; it is not modified.

        Returns
        -------
        pinocchio.Model
            The copy with the payload.

        Raises
        ------
        ValueError
            Naming the frame if the model has no such frame or it is on the fixed base; for a
            ``model`` that is not a ``pinocchio.Model``.
        """
        import pinocchio as pin

        if isinstance(model, RobotModel) or not hasattr(model, "appendBodyToJoint"):
            raise ValueError(f"attach_pinocchio needs a pinocchio.Model, got {type(model).__name__} "
                             "(a RobotModel takes Payload.attach)")
        model = model.copy()
        joint, placement = model.njoints - 1, pin.SE3.Identity()
        if self.frame is not None and model.existJointName(self.frame):
            joint = int(model.getJointId(self.frame))
        elif self.frame is not None:
            if not model.existFrame(self.frame):
                raise ValueError(f"payload frame '{self.frame}' is not a frame of the model; its frames "
                                 f"are {[f.name for f in model.frames]}")
            placed = model.frames[model.getFrameId(self.frame)]
            joint, placement = int(placed.parentJoint), placed.placement
        if joint == 0:
            raise ValueError(f"payload frame '{self.frame}' is on the fixed base")
        model.appendBodyToJoint(joint, pin.Inertia(self.mass, self.centre, self.inertia), placement)
        return model
