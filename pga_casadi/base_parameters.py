"""Base parameters: the identifiable combinations of the inertial parameters (Gautier's method).

Some columns of the regressor ``Y(q, q', q'')`` are zero or linear combinations of others for
every motion (a link's mass moment along its own joint axis, the base link's inertia about
other axes, ...), so only combinations of ``pi`` affect the torques. Stacking ``Y`` at random
states into ``W`` and factoring ``W P = Q R`` (QR with column pivoting), the first ``b``
pivoted columns (``b`` the numerical rank) are independent and the others are their
combinations, ``W_2 = W_1 R_1^-1 R_2``. Hence

    tau = Y pi = Y_1 beta,     beta = pi_1 + R_1^-1 R_2 pi_2     (b base parameters)

(Gautier, "Numerical calculation of the base inertial parameters of robots", J. Robotic
Systems 8(4), 1991). The same ``beta`` serves every time derivative: ``tau^(j) = Y_1^(j) beta``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import RobotModel
from .parameters import PARAMETER_NAMES, parameter_names
from .regressor import regressor


@dataclass
class BaseParameters:
    """The base parameters of a robot (module docstring).

    Attributes
    ----------
    independent : numpy.ndarray of int, (b,)
        indices into ``pi`` of the columns kept (``Y_1 = Y[:, independent]``).
    combination : numpy.ndarray, (b, p)
        ``beta = combination @ pi`` (p = 10n, or 10n + 10 with a payload).
    names : list of str
        ``names[k]`` is the parameter of ``pi`` that ``beta[k]`` starts from (``"m_3"``, ...).
    singular_values : numpy.ndarray
        ``|R_kk|`` of the pivoted QR, relative to the largest: the gap after ``b`` entries is
        the margin of the rank decision.
    """

    independent: np.ndarray
    combination: np.ndarray
    names: list
    singular_values: np.ndarray

    @property
    def count(self) -> int:
        """Number b of base parameters."""
        return len(self.independent)

    def of(self, pi) -> np.ndarray:
        """``beta`` of a full parameter vector ``pi``.

        Parameters
        ----------
        pi : array_like
            Inertial parameters, shape (p,) (kg, kg m, kg m^2; :mod:`pga_casadi.parameters`).

        Returns
        -------
        numpy.ndarray
            ``beta = combination @ pi``, shape (b,).

        Raises
        ------
        ValueError
            If ``pi`` does not have p entries.
        """
        pi = np.asarray(pi, dtype=float).reshape(-1)
        if pi.shape != (self.combination.shape[1],):
            raise ValueError(f"pi must have {self.combination.shape[1]} entries, got {pi.shape}")
        return self.combination @ pi

    def columns(self, Y) -> np.ndarray:
        """``Y_1``: the regressor's independent columns, ``tau = Y_1 beta``.

        Parameters
        ----------
        Y : numpy.ndarray or casadi matrix
            A regressor (or one of its time derivatives), shape (n, p).

        Returns
        -------
        numpy.ndarray or casadi matrix
            ``Y[:, independent]``, shape (n, b), the type of ``Y``.
        """
        return Y[:, [int(k) for k in self.independent]]

    def parameters(self, beta) -> np.ndarray:
        """A full ``pi`` with ``combination @ pi = beta``: the independent entries equal ``beta``, the
        others zero. Every such ``pi`` gives the same torques as ``beta``.

        Parameters
        ----------
        beta : array_like
            Base parameters, shape (b,).

        Returns
        -------
        numpy.ndarray
            ``pi``, shape (p,).

        Raises
        ------
        ValueError
            If ``beta`` does not have b entries.
        """
        beta = np.asarray(beta, dtype=float).reshape(-1)
        if beta.shape != (self.count,):
            raise ValueError(f"beta must have {self.count} entries, got {beta.shape}")
        pi = np.zeros(self.combination.shape[1])
        pi[self.independent] = beta
        return pi

    def describe(self, names: list) -> list:
        """Each base parameter as text, ``"m_3 +0.333*mcz_2 ..."``.

        Parameters
        ----------
        names : list of str
            Names of the p entries of ``pi`` (:func:`pga_casadi.parameters.parameter_names`).

        Returns
        -------
        list of str
            b strings, the linear combination of ``pi`` that each ``beta[k]`` is.
        """
        return [" ".join(f"{c:+.6g}*{names[k]}" for k, c in enumerate(row) if c != 0.0)
                for row in self.combination]


def sample_states(robot: RobotModel, count: int, seed: int = 0) -> list:
    """Random ``[q, dq, ddq]`` (each n x count): q within the position limits where finite (else
    [-pi, pi]), dq in [-2, 2], ddq in [-5, 5] (rad, rad/s, rad/s^2 or m, ...)."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi) if robot.lower is not None else -np.pi
    up = np.where(np.isfinite(robot.upper), robot.upper, np.pi) if robot.upper is not None else np.pi
    n = robot.n
    q = rng.uniform(lo, up, size=(count, n)).T
    return [q, rng.uniform(-2, 2, size=(n, count)), rng.uniform(-5, 5, size=(n, count))]


def stacked_regressor(robot: RobotModel, states: list, payload: bool = False,
                      payload_frame: str | None = None) -> np.ndarray:
    """``W`` ((n count) x p): ``Y`` at each column of ``states = [q, dq, ddq]``, stacked."""
    f = regressor(robot, order=0, payload=payload, payload_frame=payload_frame)
    count = states[0].shape[1]
    Y = np.array(f.map(count).call(list(states))[0])  # n x (p count)
    p = Y.shape[1] // count
    return np.vstack([Y[:, k * p : (k + 1) * p] for k in range(count)])


def base_parameters(
    robot: RobotModel,
    states: int = 100,
    seed: int = 0,
    tolerance: float = 1e-8,
    payload: bool = False,
    payload_frame: str | None = None,
) -> BaseParameters:
    """The base parameters of ``robot`` by QR with column pivoting of the regressor stacked at
    ``states`` random states (:func:`sample_states`).

    Parameters
    ----------
    robot : RobotModel
        The robot; its gravity is part of the regressor.
    states : int
        Number of random states ``(q, dq, ddq)`` stacked (n rows each).
    seed : int
        Seed of the random states.
    tolerance : float
        A pivot ``|R_kk|`` below ``tolerance * |R_00|`` counts as zero. Structural zeros are
        at 1e-15 and identifiable columns far above 1e-8 (``singular_values`` shows the gap).
    payload : bool
        As :func:`pga_casadi.regressor`; with ``payload`` the parameter vector is
        ``[pi; payload]`` (p = 10n + 10).
    payload_frame : str, optional
        As :func:`pga_casadi.regressor`.

    Returns
    -------
    BaseParameters
        The b independent columns, the combination ``beta = combination @ pi`` and the pivots.

    Raises
    ------
    ValueError
        Fewer stacked rows than parameters (too few ``states``), or as
        :func:`pga_casadi.regressor`.
    """
    p = 10 * robot.n + (10 if payload else 0)
    if states * robot.n < p:
        raise ValueError(f"states = {states} gives {states * robot.n} rows for {p} parameters; "
                         f"use at least {-(-p // robot.n)}")
    import scipy.linalg  # here: importing it takes 0.3 s, which ``import pga_casadi`` need not pay

    W = stacked_regressor(robot, sample_states(robot, states, seed), payload, payload_frame)
    _, R, perm = scipy.linalg.qr(W, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    relative = diag / diag[0]
    b = int(np.sum(relative > tolerance))
    independent, dependent = perm[:b], perm[b:]
    mix = scipy.linalg.solve_triangular(R[:b, :b], R[:b, b:])
    mix[np.abs(mix) < 1e-10] = 0.0
    combination = np.zeros((b, p))
    combination[np.arange(b), independent] = 1.0
    combination[:, dependent] = mix
    names = parameter_names(robot) + ([f"{n}_payload" for n in PARAMETER_NAMES] if payload else [])
    return BaseParameters(np.array(independent), combination, [names[k] for k in independent], relative)
