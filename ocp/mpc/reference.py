"""Joint references for the tracking MPC: the exact piecewise quartic of a plan, or samples."""

from __future__ import annotations

import os

import numpy as np

from ..trajectory import QuarticTrajectory

_ARRAYS = ("t", "q", "dq", "ddq", "d3q", "d4q")


class Reference:
    """A joint reference ``q(t)``: a plan's piecewise quartic, or samples interpolated linearly.

    With all of ``dq, ddq, d3q, d4q`` the reference is exact (:attr:`exact`): it holds them as
    an :class:`ocp.QuarticTrajectory` (:attr:`trajectory`), the piecewise quartic of the flat
    chain (an OCP solution of :mod:`ocp.problem`), and q(t) is its Taylor polynomial of
    ``(q, q', q'', q''')`` at ``t_k`` with the constant snap ``d4q[k]`` on ``[t_k, t_(k+1)]``.
    Otherwise q is interpolated linearly between the samples, and the derivatives given are
    kept as samples (:func:`rest_to_rest`). :meth:`from_trajectory` makes the exact reference
    of a plan.

    Parameters
    ----------
    t : (T,) array
        Sample times [s], strictly increasing, T >= 2.
    q : (T, n) array
        Joint positions at the samples [rad].
    dq : (T, n) array, optional
        Joint velocities at the samples [rad/s].
    ddq : (T, n) array, optional
        Joint accelerations at the samples [rad/s^2].
    d3q : (T, n) array, optional
        Joint jerks at the samples [rad/s^3].
    d4q : (T - 1, n) array, optional
        The snap [rad/s^4] on each interval ``[t_k, t_(k+1)]``.

    Attributes
    ----------
    trajectory : ocp.QuarticTrajectory or None
        The piecewise quartic when :attr:`exact`, else None.
    t, q, dq, ddq, d3q, d4q : numpy.ndarray or None
        The arrays above: the trajectory's own when exact, else the samples (None for a
        derivative not given).

    Raises
    ------
    ValueError
        If ``q`` has not one row per time sample, or ``t`` is not strictly increasing with at
        least 2 samples; when exact, if an array has not the shape above (naming it).
    """

    def __init__(self, t, q, dq=None, ddq=None, d3q=None, d4q=None):
        if all(value is not None for value in (dq, ddq, d3q, d4q)):
            self.trajectory = QuarticTrajectory(t, q, dq, ddq, d3q, d4q)
            # the trajectory's own arrays, not copies: the plan is held once
            t, q, dq, ddq, d3q, d4q = (getattr(self.trajectory, name) for name in _ARRAYS)
        else:
            self.trajectory = None
            t = np.asarray(t, dtype=float).reshape(-1)
            q = np.atleast_2d(np.asarray(q, dtype=float))
            if q.shape[0] != t.size:
                raise ValueError(f"q must have one row per time sample ({t.size}), got {q.shape}")
            if t.size < 2 or np.any(np.diff(t) <= 0):
                raise ValueError("t must be strictly increasing with at least 2 samples")
            # a derivative of another size fails numpy's reshape
            dq, ddq, d3q = (None if value is None else np.asarray(value, dtype=float).reshape(q.shape)
                            for value in (dq, ddq, d3q))
            if d4q is not None:
                d4q = np.asarray(d4q, dtype=float).reshape(t.size - 1, q.shape[1])
        self.t, self.q, self.dq, self.ddq, self.d3q, self.d4q = t, q, dq, ddq, d3q, d4q

    @classmethod
    def from_trajectory(cls, trajectory, t_start: float | None = None) -> Reference:
        """The exact reference of a plan, its time shifted to start at ``t_start``.

        Parameters
        ----------
        trajectory : ocp.QuarticTrajectory, ocp.Solution or ocp.Guess
            The plan: a trajectory, or a solution or guess (its trajectory is taken).
        t_start : float, optional
            Time [s] of the reference's first node; default the trajectory's own times.

        Returns
        -------
        Reference
            Exact, on the nodes ``t - t[0] + t_start``.

        Raises
        ------
        TypeError
            If ``trajectory`` is not a QuarticTrajectory and holds none.
        """
        trajectory = getattr(trajectory, "trajectory", trajectory)
        if not isinstance(trajectory, QuarticTrajectory):
            raise TypeError(f"trajectory must be an ocp.QuarticTrajectory or hold one (an "
                            f"ocp.Solution, an ocp.Guess), got {type(trajectory).__name__}")
        t = trajectory.t if t_start is None else trajectory.t - trajectory.t[0] + t_start
        return cls(t, trajectory.q, trajectory.dq, trajectory.ddq, trajectory.d3q, trajectory.d4q)

    @property
    def exact(self) -> bool:
        """True when q(t) is the piecewise quartic :attr:`trajectory`."""
        return self.trajectory is not None

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.trajectory.n if self.exact else self.q.shape[1]

    @property
    def duration(self) -> float:
        """Time from the first to the last sample [s]."""
        return self.trajectory.T if self.exact else float(self.t[-1] - self.t[0])

    def sample(self, times) -> np.ndarray:
        """The reference joint positions at ``times``.

        When :attr:`exact`, the trajectory's quartic (:meth:`ocp.QuarticTrajectory.state`);
        else linear interpolation. Held constant outside ``[t_0, t_end]`` (at the first or last
        sample).

        Parameters
        ----------
        times : float or array_like
            Times [s], any shape (flattened).

        Returns
        -------
        (len(times), n) array
            q at ``times`` [rad].
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        if not self.exact:
            return np.column_stack([np.interp(times, self.t, self.q[:, j])
                                    for j in range(self.n)])
        t, q = self.trajectory.t, self.trajectory.q
        tc = np.clip(times, t[0], t[-1])
        q_tc = np.array(self.trajectory.state(tc)[:, 0])
        q_tc[tc >= t[-1]] = q[-1]
        return q_tc

    def window(self, t: float, horizon: int, dt: float) -> np.ndarray:
        """The MPC reference window: q at ``t, t + dt, ..., t + horizon dt``.

        Parameters
        ----------
        t : float
            Time of the first row [s] (the current control step).
        horizon : int
            Number of MPC samples N (the window has N + 1 rows).
        dt : float
            MPC sample time [s].

        Returns
        -------
        (horizon + 1, n) array
            q at the window's times [rad] (:meth:`sample`): the ``q_ref`` of
            :meth:`MPCController.step`.
        """
        return self.sample(t + dt * np.arange(horizon + 1))


def load_reference(path: str | os.PathLike, t_start: float = 0.0) -> Reference:
    """A :class:`Reference` from an ``.npz`` file, its time shifted to start at ``t_start``.

    Parameters
    ----------
    path : str or os.PathLike
        An ``.npz`` with arrays ``t`` (T,) [s] and ``q`` (T, n) [rad], and optionally ``dq``,
        ``ddq``, ``d3q`` (T, n) and ``d4q`` (T - 1, n) (the layout of :meth:`ocp.Solution.save`,
        whose plan becomes the reference's :class:`ocp.QuarticTrajectory`: exact).
    t_start : float
        Time [s] of the first sample of the returned reference.

    Returns
    -------
    Reference
        The file's samples at the times ``t - t[0] + t_start`` (exact with all derivatives).

    Raises
    ------
    ValueError
        If the file lacks ``t`` or ``q`` (naming the arrays it has), or its arrays do not make
        a valid :class:`Reference`.
    """
    with np.load(path) as data:
        if "t" not in data or "q" not in data:
            raise ValueError(f"{path} must hold arrays 't' and 'q', it has {sorted(data.files)}")
        values = {k: data[k] for k in _ARRAYS if k in data}
    values["t"] = values["t"] - values["t"][0] + t_start
    return Reference(**values)


def rest_to_rest(q_start, q_goal, duration: float, samples: int = 1001,
                 t_start: float = 0.0) -> Reference:
    """Smooth point-to-point motion from rest to rest, as a sampled :class:`Reference`.

    ``q(t) = q0 + (q1 - q0) s(r)``, ``r = (t - t_start) / T``, with the 9th-order polynomial
    ``s = 126 r^5 - 420 r^6 + 540 r^7 - 315 r^8 + 70 r^9``, whose first four derivatives
    vanish at both ends (rest to rest in q, q', q'', q''', q'''').

    Parameters
    ----------
    q_start : (n,) array_like
        Start joint positions q0 [rad].
    q_goal : (n,) array_like
        Goal joint positions q1 [rad], the same shape.
    duration : float
        Duration T of the motion [s], > 0.
    samples : int
        Number of equally spaced samples, both ends included.
    t_start : float
        Time of the first sample [s].

    Returns
    -------
    Reference
        ``samples`` samples of q, q', q'', q''' (exact values of the polynomial; no ``d4q``,
        so :meth:`Reference.sample` interpolates q linearly between them).

    Raises
    ------
    ValueError
        If ``q_start`` and ``q_goal`` differ in shape, or ``duration`` is not positive.
    """
    q0 = np.asarray(q_start, dtype=float).reshape(-1)
    q1 = np.asarray(q_goal, dtype=float).reshape(-1)
    if q0.shape != q1.shape:
        raise ValueError(f"q_start and q_goal must have the same shape, "
                         f"got {q0.shape} and {q1.shape}")
    if not duration > 0:
        raise ValueError(f"duration must be positive, got {duration}")
    c = np.array([0, 0, 0, 0, 0, 126, -420, 540, -315, 70], dtype=float)
    r = np.linspace(0.0, 1.0, samples)
    poly = np.polynomial.Polynomial(c)
    s = [poly.deriv(m)(r) / duration**m if m else poly(r) for m in range(4)]
    dqs = q1 - q0
    return Reference(t_start + r * duration, q0 + np.outer(s[0], dqs), np.outer(s[1], dqs),
                     np.outer(s[2], dqs), np.outer(s[3], dqs))

