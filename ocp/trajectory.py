"""The sampled trajectory of a plan: a piecewise quartic of the flat output q.

On a grid ``t_0 < t_1 < ... < t_N`` the trajectory holds the state ``(q, q', q'', q''')`` at
every node and one constant snap ``q''''`` per interval; on ``[t_k, t_(k+1)]`` q is the Taylor
polynomial

    q(t_k + s) = q_k + s q'_k + s^2/2 q''_k + s^3/6 q'''_k + s^4/24 q''''_k,

the exact motion of the integrator chain (:mod:`ocp.integrator_chain`). An initial guess
(:class:`ocp.Guess`) and a solution (:class:`ocp.Solution`) carry one, on the uniform grid
``t_k = k T / N``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .integrator_chain import propagate


@dataclass
class QuarticTrajectory:
    """A piecewise quartic q(t) (module docstring): node states and one snap per interval.

    Arrays are time-major; n joints, N intervals, units rad (m for a prismatic joint) and s.

    Parameters
    ----------
    t : array_like, shape (N+1,)
        Node times [s], strictly increasing, N >= 1.
    q, dq, ddq, d3q : array_like, shape (N+1, n)
        ``q, q', q'', q'''`` at the nodes [rad, rad/s, rad/s^2, rad/s^3].
    d4q : array_like, shape (N, n)
        The constant ``q''''`` on each interval ``[t_k, t_(k+1)]`` [rad/s^4].

    Raises
    ------
    ValueError
        If ``t`` is not finite and strictly increasing with at least 2 nodes, or an array does
        not have the shape above (naming it).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    d3q: np.ndarray
    d4q: np.ndarray

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=float)
        if self.t.ndim != 1 or self.t.size < 2 or not np.all(np.isfinite(self.t)) \
                or np.any(np.diff(self.t) <= 0):
            raise ValueError(f"t must be finite and strictly increasing, with at least 2 nodes; "
                             f"got shape {self.t.shape}")
        self.q = np.asarray(self.q, dtype=float)
        if self.q.ndim != 2 or self.q.shape[0] != self.t.size:
            raise ValueError(f"q must have shape (N+1, n) = ({self.t.size}, n), got {self.q.shape}")
        N, n = self.t.size - 1, self.q.shape[1]
        for name, shape in (("dq", (N + 1, n)), ("ddq", (N + 1, n)), ("d3q", (N + 1, n)),
                            ("d4q", (N, n))):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {value.shape}")
            setattr(self, name, value)

    @classmethod
    def on_grid(cls, T: float, nodes: np.ndarray, d4q: np.ndarray) -> QuarticTrajectory:
        """The trajectory on the uniform grid ``t_k = k T / N`` from stacked node states.

        Parameters
        ----------
        T : float
            Duration [s], > 0.
        nodes : array_like, shape (N+1, 4, n)
            ``nodes[k] = (q, q', q'', q''')(t_k)``.
        d4q : array_like, shape (N, n)
            q'''' on each interval [rad/s^4].

        Returns
        -------
        QuarticTrajectory
            With ``t = linspace(0, T, N + 1)``.

        Raises
        ------
        ValueError
            If T is not a positive duration or ``nodes`` does not have shape (N+1, 4, n).
        """
        T = float(T)
        if not np.isfinite(T) or T <= 0:
            raise ValueError(f"T must be a positive duration [s], got {T}")
        d4q = np.asarray(d4q, dtype=float)
        nodes = np.asarray(nodes, dtype=float)
        if d4q.ndim != 2 or nodes.shape != (d4q.shape[0] + 1, 4, d4q.shape[1]):
            raise ValueError(f"nodes must have shape (N+1, 4, n) for d4q of shape (N, n) = "
                             f"{d4q.shape}, got {nodes.shape}")
        return cls(np.linspace(0.0, T, d4q.shape[0] + 1), *(nodes[:, i] for i in range(4)), d4q)

    @property
    def N(self) -> int:
        """Number of intervals."""
        return self.d4q.shape[0]

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q.shape[1]

    @property
    def T(self) -> float:
        """Duration ``t_N - t_0`` [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def nodes(self) -> np.ndarray:
        """The node states stacked, shape (N+1, 4, n): ``nodes[k] = (q, q', q'', q''')(t_k)``."""
        return np.stack([self.q, self.dq, self.ddq, self.d3q], axis=1)

    def state(self, t) -> np.ndarray:
        """The exact state ``(q, q', q'', q''')`` at the times ``t``.

        At a node the interval to its right is used (at the last node the last interval).

        Parameters
        ----------
        t : float or array_like, shape (m,)
            Times [s] in ``[t_0, t_N]``.

        Returns
        -------
        numpy.ndarray, shape (m, 4, n)

        Raises
        ------
        ValueError
            For times outside ``[t_0, t_N]``.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        slack = 1e-12 * max(self.T, abs(self.t[-1]))
        if np.any(t < self.t[0] - slack) or np.any(t > self.t[-1] + slack):
            raise ValueError(f"times must lie in [{self.t[0]}, {self.t[-1]}]")
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.N - 1)
        return propagate(self.nodes[k], self.d4q[k], t - self.t[k])
