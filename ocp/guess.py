"""Initial guesses for :class:`ocp.PointToPoint`: a ruckig trajectory or a straight line at rest at its ends.

``ruckig`` computes the time-optimal, time-synchronised trajectory of every joint between two
states under box limits on velocity, acceleration and jerk (Berscheid and Kroeger, RSS 2021).
Its jerk is piecewise constant, so q'''' is a sum of Dirac pulses and tau'' (hence the motor
torque u of an elastic joint) is unbounded at the switches: the sampled trajectory is a
*guess*, not a feasible plan. Its duration initialises the final time T; since the OCP keeps
ruckig's velocity, acceleration and jerk limits and adds more, that duration is also a lower
bound of the minimum time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .trajectory import QuarticTrajectory


@dataclass
class Guess:
    """The initial guess of a plan: a trajectory on the grid ``t_k = k T / N`` and its origin.

    Parameters
    ----------
    trajectory : QuarticTrajectory
        The node states ``(q, q', q'', q''')(t_k)`` and q'''' per interval, on the uniform grid
        from 0 to T (:meth:`ocp.trajectory.QuarticTrajectory.on_grid`).
    source : str
        Where it came from (``"ruckig"``, ``"linear"``, ``"coarse"``).
    solve_seconds : float
        Solver time spent to obtain it [s] (the coarse grid's solve of
        :meth:`ocp.PointToPoint.coarse_guess`; 0 for the others).
    """

    trajectory: QuarticTrajectory
    source: str
    solve_seconds: float = 0.0

    @property
    def T(self) -> float:
        """Duration [s]."""
        return self.trajectory.T

    @property
    def N(self) -> int:
        """Number of intervals N of the grid."""
        return self.trajectory.N

    @property
    def t(self) -> np.ndarray:
        """The grid times ``t_k = k T / N`` [s], shape (N+1,)."""
        return self.trajectory.t


class RuckigTrajectory:
    """A time-synchronised jerk-limited ruckig trajectory, with its exact (piecewise constant) jerk.

    Every joint moves from ``start`` to ``goal`` in the same, minimal time under the box limits
    ``|q'| <= velocity_limit``, ``|q''| <= acceleration_limit``, ``|q'''| <= jerk_limit``. The
    jerk is constant on each phase of ruckig's profile: the brake pre-trajectory (only when the
    start violates a limit), then the seven phases of the profile.

    Parameters
    ----------
    start, goal : sequence of three array_like, each shape (n,)
        ``(q, q', q'')`` at the start and at the end [rad, rad/s, rad/s^2]; the goal jerk
        cannot be prescribed in ruckig.
    velocity_limit, acceleration_limit, jerk_limit : float or array_like, shape (n,)
        Symmetric bounds on q' [rad/s], q'' [rad/s^2] and q''' [rad/s^3], finite and positive;
        a scalar applies to every joint.
    minimum_duration : float, optional
        Stretches the trajectory to at least this long [s].

    Attributes
    ----------
    trajectory : ruckig.Trajectory
        ruckig's trajectory (its ``at_time`` gives q, q', q'').
    n : int
        Number of joints.
    duration : float
        Duration of the trajectory [s].

    Raises
    ------
    ValueError
        If a limit is not finite and positive for every joint (naming the limit), or if ruckig
        cannot compute a trajectory (with ruckig's result).
    """

    def __init__(self, start: Sequence, goal: Sequence, velocity_limit, acceleration_limit,
                 jerk_limit, minimum_duration: float | None = None):
        from ruckig import InputParameter, Result, Ruckig, Trajectory

        q0, dq0, ddq0 = (np.asarray(v, dtype=float).reshape(-1) for v in start)
        q1, dq1, ddq1 = (np.asarray(v, dtype=float).reshape(-1) for v in goal)
        n = q0.size
        limits = {}
        for name, value in (("velocity_limit", velocity_limit),
                            ("acceleration_limit", acceleration_limit),
                            ("jerk_limit", jerk_limit)):
            arr = np.broadcast_to(np.asarray(value, dtype=float), (n,))
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ValueError(f"ruckig needs a finite positive {name} for every joint, "
                                 f"got {arr}")
            limits[name] = arr
        inp = InputParameter(n)
        inp.current_position, inp.current_velocity, inp.current_acceleration = q0, dq0, ddq0
        inp.target_position, inp.target_velocity, inp.target_acceleration = q1, dq1, ddq1
        inp.max_velocity = limits["velocity_limit"]
        inp.max_acceleration = limits["acceleration_limit"]
        inp.max_jerk = limits["jerk_limit"]
        if minimum_duration is not None:
            inp.minimum_duration = float(minimum_duration)
        self.trajectory = Trajectory(n)
        result = Ruckig(n).calculate(inp, self.trajectory)
        if result not in (Result.Working, Result.Finished):
            raise ValueError(f"ruckig could not compute a trajectory: {result}")
        self.n = n
        self.duration = float(self.trajectory.duration)
        # Jerk switching times and values per joint: the brake pre-trajectory (only when the
        # start violates a limit), then the seven phases of the profile.
        self._switch, self._jerk = [], []
        for profile in self.trajectory.profiles[0]:
            durations = list(profile.brake.t) + list(profile.t)
            jerks = list(profile.brake.j) + list(profile.j)
            self._switch.append(np.cumsum(durations))
            self._jerk.append(np.asarray(jerks, dtype=float))

    def jerk(self, t: np.ndarray) -> np.ndarray:
        """The jerk q'''(t), right-continuous (at a switch, the value of the phase that starts).

        Parameters
        ----------
        t : array_like, shape (m,)
            Times [s] from the start of the trajectory.

        Returns
        -------
        numpy.ndarray, shape (m, n)
            q''' [rad/s^3]; zero after the end.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.zeros((t.size, self.n))
        for i in range(self.n):
            phase = np.searchsorted(self._switch[i], t, side="right")
            inside = phase < self._jerk[i].size
            out[inside, i] = self._jerk[i][phase[inside]]
        return out

    def sample(self, t: np.ndarray) -> np.ndarray:
        """The state ``(q, q', q'', q''')`` at the times ``t``.

        Parameters
        ----------
        t : array_like, shape (m,)
            Times [s] from the start; after the end, q, q', q'' are those of the end and the
            jerk is zero.

        Returns
        -------
        numpy.ndarray, shape (m, 4, n)
            ``x[k] = (q, q', q'', q''')(t[k])``, the jerk as in :meth:`jerk`.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        x = np.zeros((t.size, 4, self.n))
        for k, tk in enumerate(t):
            x[k, :3] = np.array(self.trajectory.at_time(float(min(tk, self.duration)))[:3])
        x[:, 3] = self.jerk(t)
        return x


def _grid(N, T) -> tuple[int, float | None]:
    """N (an integer >= 1) and T (None or a positive finite duration [s]), checked."""
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
        raise ValueError(f"N must be an integer >= 1 (intervals of the grid), got {N!r}")
    if T is not None:
        T = float(T)
        if not np.isfinite(T) or T <= 0:
            raise ValueError(f"T must be a positive duration [s], got {T}")
    return int(N), T


def ruckig_guess(start: Sequence, goal: Sequence, N: int, velocity_limit, acceleration_limit,
                 jerk_limit, minimum_duration: float | None = None) -> Guess:
    """The ruckig trajectory between ``start`` and ``goal``, sampled on N intervals of its own duration.

    q'''' on interval k is the jerk difference over the interval divided by its length,
    ``(q'''(t_{k+1}) - q'''(t_k)) N / T`` (the Dirac pulses of ruckig spread over the
    interval), with the jerk at T set to zero: the OCP asks for rest.

    Parameters
    ----------
    start, goal : sequence of three array_like, each shape (n,)
        ``(q, q', q'')`` at the start and at the end [rad, rad/s, rad/s^2].
    N : int
        Number of intervals of the grid.
    velocity_limit, acceleration_limit, jerk_limit : float or array_like, shape (n,)
        Symmetric bounds on q' [rad/s], q'' [rad/s^2] and q''' [rad/s^3], finite and positive;
        a scalar applies to every joint.
    minimum_duration : float, optional
        Stretches the trajectory to at least this long [s].

    Returns
    -------
    Guess
        On N intervals of the ruckig trajectory's duration, ``source = "ruckig"``.

    Raises
    ------
    ValueError
        As :class:`RuckigTrajectory`: a limit not finite and positive, or ruckig failing;
        N not an integer >= 1.
    """
    N, _ = _grid(N, None)
    traj = RuckigTrajectory(start, goal, velocity_limit, acceleration_limit, jerk_limit,
                            minimum_duration)
    T = traj.duration
    t = np.linspace(0.0, T, N + 1)
    x = traj.sample(t)
    x[-1, 3] = 0.0  # the jerk after the end is zero; the OCP asks for rest
    d4q = np.diff(x[:, 3], axis=0) / (T / N)
    return Guess(QuarticTrajectory.on_grid(T, x, d4q), source="ruckig")


def line_profile(N: int) -> tuple[np.ndarray, np.ndarray]:
    """The time law of :func:`linear_guess` on T = 1: ``s(sigma)`` from 0 to 1, at rest at both
    ends, with the least ``sum_k (d4s_k)^2`` among the motions of the planner's chain.

    The chain is the planner's: on each of the N intervals the fourth derivative ``d4s`` is
    constant and the state (s and its first three derivatives) at the next node is its exact
    Taylor step. The boundary states ``(0, 0, 0, 0)`` and ``(1, 0, 0, 0)`` fix 4 linear
    conditions on the N values of ``d4s``; the least-norm solution is ``M^T (M M^T)^-1 e_1``
    with ``M`` the chain's reachability matrix (a sampled minimum-snap profile).

    Returns
    -------
    tuple of numpy.ndarray
        The states at the nodes, shape (N+1, 4), and ``d4s`` per interval, shape (N,).
    """
    N, _ = _grid(N, None)
    h = 1.0 / N
    A = np.array([[h ** (j - i) / math.factorial(j - i) if j >= i else 0.0 for j in range(4)]
                  for i in range(4)])
    B = np.array([h ** (4 - i) / math.factorial(4 - i) for i in range(4)])
    M = np.empty((4, N))
    P = np.eye(4)
    for k in range(N - 1, -1, -1):  # column k: the effect of d4s_k on the end state
        M[:, k] = P @ B
        P = P @ A
    d4s = M.T @ np.linalg.solve(M @ M.T, np.array([1.0, 0.0, 0.0, 0.0]))
    states = np.zeros((N + 1, 4))
    for k in range(N):
        states[k + 1] = A @ states[k] + B * d4s[k]
    return states, d4s


#: the grid on which :func:`line_duration` measures the peaks of the time law
_PROFILE_N = 200


def line_duration(q_start, q_goal, limits: Sequence) -> float:
    """The shortest duration at which the line of :func:`linear_guess` keeps ``limits``.

    ``limits``: bounds on ``|q'|, |q''|, |q'''|`` per joint (a prefix of them; None for none).
    Derivative r of the line scales with ``T^-r``, so T is the largest
    ``(|q_goal - q_start|_j max|s^(r)| / limit_j)^(1/r)`` (at least 0.01 s).
    """
    delta = np.abs(np.asarray(q_goal, dtype=float) - np.asarray(q_start, dtype=float))
    states, _ = line_profile(_PROFILE_N)
    T = 1e-2
    for r, limit in enumerate(limits, start=1):
        if limit is None:
            continue
        peak = float(np.max(np.abs(states[:, r])))
        T = max(T, float(np.max((delta * peak / np.asarray(limit, dtype=float)) ** (1.0 / r))))
    return T


def linear_guess(q_start, q_goal, N: int, T: float) -> Guess:
    """Straight line from ``q_start`` to ``q_goal``, at rest at both ends.

    ``q(t) = q_start + s(t / T) (q_goal - q_start)`` with the time law ``s`` of
    :func:`line_profile`: the states at the nodes and q'''' per interval satisfy the planner's
    chain and rest at both ends exactly, so a solver starts without a violated equality row
    (on a line at constant velocity the boundary velocities are violated, and fatrop's first
    iterations are a restoration phase).

    Parameters
    ----------
    q_start, q_goal : array_like, shape (n,)
        Link positions at t = 0 and t = T [rad or m].
    N : int
        Number of intervals of the grid.
    T : float
        Duration [s] (:func:`line_duration`: the shortest within given limits).

    Returns
    -------
    Guess
        On the grid of N intervals, ``source = "linear"``.

    Raises
    ------
    ValueError
        If N is not an integer >= 1, T not a positive finite duration, or q_start and q_goal
        not finite vectors of one size.
    """
    N, T = _grid(N, T)
    q0 = np.asarray(q_start, dtype=float).reshape(-1)
    q1 = np.asarray(q_goal, dtype=float).reshape(-1)
    if q0.shape != q1.shape or not (np.all(np.isfinite(q0)) and np.all(np.isfinite(q1))):
        raise ValueError(f"q_start and q_goal must be finite and of one size, got shapes "
                         f"{np.shape(q_start)} and {np.shape(q_goal)}")
    states, d4s = line_profile(N)
    delta = q1 - q0
    x = states[:, :, None] * delta[None, None, :] / (T ** np.arange(4))[None, :, None]
    x[:, 0] += q0
    d4q = d4s[:, None] * delta[None, :] / T ** 4
    return Guess(QuarticTrajectory.on_grid(T, x, d4q), source="linear")
