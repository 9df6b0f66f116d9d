"""The elastic-joint robot as a plant to simulate: Pinocchio's ABA on the link side.

No code of ``pga_casadi`` is in this loop, so a simulation checks plans made with our inverse
dynamics independently. State ``x = [q, q', theta, theta']`` (4n), input the motor torque u:

    q''     = ABA(q, q', K (theta - q) - D_l q')                            (link side, Pinocchio)
    theta'' = (u - D theta' - F_c tanh(theta' / v_c) - K (theta - q)) / B    (motor side)

with the optional friction of a real drive: link-side viscous damping ``D_l``, motor-side
Coulomb friction ``F_c`` (smoothed over ``v_c``, default 1 mrad/s, so that the integrator
sees a continuous right-hand side), on top of the motor damping D of the SEA parameters.

:meth:`ElasticJointPlant.simulate` is the one simulator (open loop ``u(t)`` or feedback
``u(t, x)``) and :class:`PlantTrajectory` its one result; the plan check and the motor loop of
:mod:`ocp.simulate` and the MPC's closed loop run on it. A payload enters the plant as a
Pinocchio model with the body appended (:meth:`pga_casadi.Payload.attach_pinocchio`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

import pga_casadi as pc
from pga_casadi.validation import joint_vector

from .sea import SEAParameters, check_sea


@dataclass
class PlantTrajectory:
    """A simulation of the plant: the state columns and the applied motor torque at times ``t``.

    Returned by :meth:`ElasticJointPlant.simulate` and :func:`ocp.simulate.track`.

    Parameters
    ----------
    t : numpy.ndarray, shape (m,)
        Times [s].
    q, dq : numpy.ndarray, shape (m, n)
        Link positions and velocities [rad, rad/s; m, m/s for a prismatic joint].
    theta, dtheta : numpy.ndarray, shape (m, n)
        Motor angles and velocities [rad, rad/s].
    u : numpy.ndarray, shape (m, n)
        The motor torque applied at ``t`` [Nm].
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    u: np.ndarray

    @property
    def x(self) -> np.ndarray:
        """The state ``[q, q', theta, theta']`` at ``t``, shape (m, 4n)."""
        return np.hstack([self.q, self.dq, self.theta, self.dtheta])

    @classmethod
    def from_states(cls, t: np.ndarray, X: np.ndarray, U: np.ndarray) -> PlantTrajectory:
        """From times (m,), states (m, 4n) and torques (m, n)."""
        n = U.shape[1]
        return cls(t, X[:, :n], X[:, n:2 * n], X[:, 2 * n:3 * n], X[:, 3 * n:], U)

    @classmethod
    def concatenate(cls, parts: Sequence[PlantTrajectory]) -> PlantTrajectory:
        """The pieces one after the other (times as they are, e.g. shifted by the caller)."""
        return cls(*(np.concatenate([getattr(p, k) for p in parts]) for k in
                     ("t", "q", "dq", "theta", "dtheta", "u")))


class ElasticJointPlant:
    """Spong's elastic-joint model of ``robot`` with actuators ``sea``, simulated with Pinocchio.

    The state is ``x = [q, q', theta, theta']`` (4n), the input the motor torque u (n); the
    dynamics, with the optional drive friction, are those of the module docstring.

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The serial robot, n joints (its joint order and :meth:`pinocchio_configuration`).
    sea : SEAParameters
        The actuators: stiffness K, motor inertia B, motor damping D.
    pinocchio_model : pinocchio.Model, optional
        Overrides the robot's own Pinocchio model (for model mismatch, e.g. a payload: see
        :meth:`pga_casadi.Payload.attach_pinocchio`); it must have the same joints. Default
        ``robot.require_pinocchio()``.
    link_damping : float or (n,) array_like, optional
        Link-side viscous damping ``D_l`` [Nm s/rad], >= 0; scalars broadcast; None for none.
    motor_coulomb : float or (n,) array_like, optional
        Motor-side Coulomb friction ``F_c`` [Nm], >= 0; scalars broadcast; None for none.
    coulomb_velocity : float
        The smoothing ``v_c`` of the Coulomb friction [rad/s], > 0.

    Raises
    ------
    TypeError
        If ``sea`` is not an :class:`SEAParameters`.
    ValueError
        If ``sea`` is for another number of joints, a friction parameter is negative or of the
        wrong size (naming it), ``coulomb_velocity`` is not positive, ``pinocchio_model`` has
        another number of velocity coordinates than the robot has joints, or the robot has no
        Pinocchio model and none is given.
    """

    def __init__(self, robot: pc.RobotModel, sea: SEAParameters, pinocchio_model=None,
                 link_damping=None, motor_coulomb=None, coulomb_velocity: float = 1e-3):
        check_sea(robot, sea)
        self.link_damping = joint_vector(link_damping, robot.n, "link_damping",
                                         sign="nonnegative", allow_none=True)
        self.motor_coulomb = joint_vector(motor_coulomb, robot.n, "motor_coulomb",
                                          sign="nonnegative", allow_none=True)
        if not (np.isfinite(coulomb_velocity) and coulomb_velocity > 0):
            raise ValueError(f"coulomb_velocity must be > 0 [rad/s], got {coulomb_velocity!r}")
        self.coulomb_velocity = float(coulomb_velocity)
        self.robot = robot
        self.sea = sea
        self.model = pinocchio_model if pinocchio_model is not None else robot.require_pinocchio()
        if self.model.nv != robot.n:
            raise ValueError(f"pinocchio_model has nv = {self.model.nv}, the robot has {robot.n} joints")
        self.data = self.model.createData()
        # one coordinate per joint in joint order (no continuous joints): q is Pinocchio's
        # configuration as it is, without the per-call conversion of pinocchio_configuration
        self._q_is_configuration = self.model.nq == robot.n and all(
            self.model.joints[i + 1].nq == 1 and self.model.joints[i + 1].idx_q == i
            for i in range(robot.n))

    def _configuration(self, q: np.ndarray) -> np.ndarray:
        return q if self._q_is_configuration else self.robot.pinocchio_configuration(q)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.robot.n

    def rhs(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Time derivative of the state ``x = [q, q', theta, theta']`` under motor torque u.

        Link side by Pinocchio's ABA, motor side as in the module docstring.

        Parameters
        ----------
        x : (4n,) array
            The state ``[q, q', theta, theta']`` [rad, rad/s, rad, rad/s].
        u : (n,) array
            Motor torque [Nm].

        Returns
        -------
        (4n,) array
            ``[q', q'', theta', theta'']`` [rad/s, rad/s^2, rad/s, rad/s^2].

        Raises
        ------
        ValueError
            If ``x`` has not 4n entries or ``u`` not n (naming it and the shape).
        """
        n = self.n
        x = np.asarray(x, dtype=float)
        if x.shape != (4 * n,):
            raise ValueError(f"x must have shape (4n,) = ({4 * n},) [q, dq, theta, dtheta], got {x.shape}")
        u = np.asarray(u, dtype=float)
        if u.shape != (n,):
            raise ValueError(f"u must have shape (n,) = ({n},), got {u.shape}")
        return self._rhs(x, u)

    def _rhs(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """:meth:`rhs` without the checks of its arguments (the integrator's inner loop)."""
        import pinocchio as pin

        n = self.n
        q, dq, theta, dtheta = x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]
        spring = self.sea.stiffness * (theta - q)
        link = spring if self.link_damping is None else spring - self.link_damping * dq
        ddq = pin.aba(self.model, self.data, self._configuration(q), dq, link)
        motor = u - self.sea.motor_damping * dtheta - spring
        if self.motor_coulomb is not None:
            motor = motor - self.motor_coulomb * np.tanh(dtheta / self.coulomb_velocity)
        ddtheta = motor / self.sea.motor_inertia
        return np.concatenate([dq, ddq, dtheta, ddtheta])

    def rest_state(self, q) -> np.ndarray:
        """The static equilibrium at q: ``theta = q + K^-1 g(q)``, zero velocities.

        ``g`` is the plant's own (Pinocchio) gravity torque, so the state is at rest in the
        plant even when its model differs from the controller's.

        Parameters
        ----------
        q : (n,) array_like
            Joint positions [rad].

        Returns
        -------
        (4n,) array
            ``[q, 0, theta, 0]`` [rad, rad/s, rad, rad/s].

        Raises
        ------
        ValueError
            If ``q`` has not n entries.
        """
        import pinocchio as pin

        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.n,):
            raise ValueError(f"q must have {self.n} entries, got {q.shape}")
        g = pin.computeGeneralizedGravity(self.model, self.data, self._configuration(q))
        z = np.zeros_like(q)
        return np.concatenate([q, z, q + g / self.sea.stiffness, z])

    def simulate(
        self,
        u_of_t: Callable,
        x0: np.ndarray,
        t_final: float,
        t_eval: Optional[np.ndarray] = None,
        method: str = "Radau",
        rtol: float = 1e-10,
        atol: float = 1e-10,
        max_step: float = np.inf,
        feedback: bool = False,
    ) -> PlantTrajectory:
        """Integrate from ``x0`` over ``[0, t_final]`` with ``scipy.integrate.solve_ivp``: the
        one simulator of the plant (the plan check :func:`ocp.simulate.simulate`, the motor
        loop :func:`ocp.simulate.track` and the MPC's closed loop run on it).

        Parameters
        ----------
        u_of_t : callable
            ``u_of_t(t) -> (n,) array``: the motor torque [Nm] at time t [s] (from 0); with
            ``feedback=True``, ``u_of_t(t, x)`` of the state x (4n) too. The torque must be
            smooth on the interval (integrate across a jump in two calls).
        x0 : (4n,) array_like
            Initial state ``[q, q', theta, theta']`` [rad, rad/s, rad, rad/s].
        t_final : float
            End time [s], > 0.
        t_eval : array, optional
            Times [s] in ``[0, t_final]`` to return the state at; None for the integrator's own
            steps.
        method : str
            The ``solve_ivp`` method (default the implicit ``"Radau"``).
        rtol, atol : float
            Relative and absolute tolerances of the integrator.
        max_step : float
            Largest step [s].
        feedback : bool
            Whether ``u_of_t`` takes the state as its second argument.

        Returns
        -------
        PlantTrajectory
            The state and the torque ``u_of_t`` gave, at the returned times.

        Raises
        ------
        TypeError
            If ``u_of_t`` is not callable (e.g. the arguments swapped).
        ValueError
            If ``x0`` has not 4n entries or ``t_final`` is not a positive number.
        RuntimeError
            With the integrator's message if it fails.
        """
        from scipy.integrate import solve_ivp

        if not callable(u_of_t):
            raise TypeError(f"u_of_t must be a function of t (the torque [Nm]), got "
                            f"{type(u_of_t).__name__}: simulate(u_of_t, x0, t_final)")
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (4 * self.n,):
            raise ValueError(f"x0 must have 4n = {4 * self.n} entries [q, dq, theta, dtheta], got {x0.shape}")
        if not (np.isfinite(t_final) and t_final > 0):
            raise ValueError(f"t_final must be a positive number [s], got {t_final!r}")
        control = u_of_t if feedback else (lambda t, x: u_of_t(t))
        n = self.n

        def rhs(t, x):
            u = np.asarray(control(t, x), dtype=float)
            if u.shape != (n,):
                raise ValueError(f"the torque must have shape (n,) = ({n},), got {u.shape}")
            return self._rhs(x, u)

        sol = solve_ivp(
            rhs, (0.0, float(t_final)), x0, method=method,
            t_eval=t_eval, rtol=rtol, atol=atol, max_step=max_step,
        )
        if not sol.success:
            raise RuntimeError(f"simulation failed at t = {sol.t[-1]:.6g} s: {sol.message}")
        X = sol.y.T
        U = np.array([np.asarray(control(t, x), dtype=float).reshape(self.n) for t, x in zip(sol.t, X)])
        return PlantTrajectory.from_states(sol.t, X, U.reshape(len(sol.t), self.n))

