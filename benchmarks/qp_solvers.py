"""Benchmark: the embedded MPC's QP solver (``ocp/mpc/c/dualqp.c``) against established solvers
on the condensed QPs the Panda controller actually solves.

Capture (``--capture``)
    The Panda closed loop (:func:`ocp.mpc.panda.panda_tracking_mpc`, the plant
    :func:`ocp.mpc.panda.mismatched_plant` with a 1 kg payload and -10 % stiffness, the
    minimum-time plan :func:`ocp.mpc.panda.minimum_time_reference`) is run with the Python
    controller :class:`ocp.mpc.MPCController`, once without and once with white noise of
    1e-5 rad on the encoders ``(q, theta)``. Before
    each QP the controller's arguments of ``mpc.qp_data`` (flat state xhat, shifted plan vbar,
    clipped reference window, disturbance d) are recorded; they are stored in
    ``benchmarks/results/qp_solvers_capture.npz`` (a few hundred kB), and the QP of a step is
    ``mpc.qp_data(xhat, vbar, qref, d)`` again. ``--test-data`` writes a few QPs of the capture
    in full as the QPs of the CI test (``tests/data/panda_mpc_qps.npz``, :data:`TEST_DATA`);
    the stored ones are hard QPs (158-159 active rows) of the previous state conversion, which
    the encoder-only controller no longer produces, so ``--capture`` leaves them alone.

Solvers, each on the same QP (160 variables: 140 scaled snaps and 20 slacks; 720 two-sided
rows of which 560 are soft)
    * ``dualqp``: ours (Goldfarb-Idnani with the constant inverse Hessian factor J0), through
      ctypes, on the condensed two-sided form with per-row slacks, as the exported C calls it.
    * ``daqp``: DAQP's C library through its own Python module (``daqp.solve``, dual
      active-set, Arnstrom et al. 2022), on the one-sided form (:func:`one_sided`); the
      call factorises H and forms its row products every time, as it must when the rows change.
    * ``quadprog``: Goldfarb-Idnani in Fortran (``quadprog.solve_qp``) given the same factor
      J0 (``factorized=True``), on the one-sided form as ``C' z >= b``.
    * ``hpipm``: HPIPM's interior-point Riccati solver (Frison and Diehl 2020, the solver of
      acados) on the stage-wise form (:class:`StageWiseQP`): states ``x~_k`` (the scaled
      flat-state deviation, 4n, plus the slack of stage k) and inputs ``dv~_k`` (and the next
      stage's slack), the chain as equality constraints, the same rows per stage; called
      directly through ctypes (:mod:`benchmarks.hpipm`, the CasADi wheel's ``libhpipm``: only
      the real bounds, x_0 eliminated), timed with the copy of the stage data and as HPIPM's
      own ``d_ocp_qp_ipm_solve``.
    * ``hpipm_casadi``: the same stage-wise QP through CasADi's ``hpipm`` conic plugin (which
      bounds every variable, +-1e8 where it has no bound); solver-only time ``t_wall_solver``.
    * ``casadi_daqp``: the CasADi DAQP plugin (the Python twin's solver), for reference: its
      time is mostly CasADi's (compare ``daqp``).

Every solver's z is compared with dualqp's (``max |z - z_dualqp| / max |z_dualqp|``) and must
agree to 1e-6 before it is timed; the stage-wise form is checked to reproduce the condensed
rows and Hessian first. Times are medians of ``--repeats`` cold solves of each QP
(``time.perf_counter``, garbage collector off), then the median and maximum over the QPs of a
regime (one timed solve where the first took longer than :data:`SLOW`); the Python call
overhead (a few us) is included for the Python-called solvers.

    nice python -m benchmarks.qp_solvers [--capture] [--repeats 5]

writes ``benchmarks/results/qp_solvers.json`` and ``.md``.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.qp_solvers")

import argparse
import gc
import json
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

import pga_casadi as pc
from ocp.mpc.dualqp import DualQP
from ocp.mpc.formulation import chain_matrices
from ocp.testing.condensed_qp import CondensedQP, one_sided, relative_difference, save_qps

from .hpipm import HPIPM
from .hpipm import STATUS as STATUS_HPIPM

RESULTS = Path(__file__).resolve().parent / "results"
CAPTURE = RESULTS / "qp_solvers_capture.npz"
TEST_DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "panda_mpc_qps.npz"
#: the closed loops of the capture: (regime, noise standard deviations of the encoders (q, theta)
#: [rad]); the controller has encoders only (ocp.mpc.estimator)
REGIMES = (("nominal", None), ("noisy", (1e-5, 1e-5)))
PAYLOAD, STIFFNESS_ERROR, T_FINAL = 1.0, -0.1, 1.2
#: a QP with more active rows than this (at dualqp's solution) is in the "many active" regime
MANY_ACTIVE = 20
#: agreement with dualqp required before a solver is timed (relative, infinity norm)
AGREEMENT = 1e-6
#: the solvers' tolerances: dualqp and DAQP at the controller's primal tolerance, no iteration
#: cap that would stop them before the solution (the controller stops at qp_max_iter = 200)
TOL, MAX_ITER = 1e-8, 100000
#: HPIPM: its robust preset; stationarity to 1e-6 (absolute: the stalled level on the hard QPs is
#: 1e-8..1e-6 with z already within 1e-11), complementarity 1e-10 (1e-8 leaves z 1e-5 off)
HPIPM_MODE, HPIPM_ITER_MAX = "robust", 200
HPIPM_TOL = {"tol_stat": 1e-6, "tol_eq": 1e-8, "tol_ineq": 1e-8, "tol_comp": 1e-10}
#: a solver whose first solve of a QP took longer than this [s] is timed once on it
SLOW = 0.1


# -- the QPs -------------------------------------------------------------------------------
def condensed_qp(mpc, xhat, vbar, qref, d) -> CondensedQP:
    """The controller's QP at one step: ``mpc.qp_data`` with the controller's arguments."""
    g, at, lo, hi = mpc.qp_data(xhat, vbar, qref, d)
    sp = at.sparsity()
    return CondensedQP(mpc.hessian, mpc.hessian_inverse_factor, np.array(g).ravel(),
                       np.array(sp.colind(), dtype=np.intc), np.array(sp.row(), dtype=np.intc),
                       np.array(at.nonzeros()), np.array(lo).ravel(), np.array(hi).ravel(),
                       np.asarray(mpc.row_slack, dtype=np.intc))


# -- the stage-wise form ---------------------------------------------------------------------
class StageWiseQP:
    """The condensed QP of ``mpc`` written stage-wise for an OCP-structured solver (HPIPM).

    Variables, in the order ``[x_0, u_0, x_1, u_1, ..., x_N]``: ``x_0 = dx~_0`` (4n, fixed at 0:
    the guess starts at the measured state), ``x_k = (dx~_k, s_k)`` (4n + 1, k >= 1) and
    ``u_k = (dv~_k, s_(k+1))`` (n + 1): the scaled flat-state and snap deviations of
    :mod:`ocp.mpc.formulation` (``x = diag(sx) x~``, ``sx = T^-j`` per derivative j, ``v = T^-4
    v~``, T = N dt) and the stage slacks, which the inputs carry one stage ahead. Equalities
    ``x_(k+1) = [A~ 0; 0 0] x_k + [B~ 0; 0 1] u_k`` (the exact chain). Rows of stage k: the
    torque rows ``Ju_k (dx~_k, dv~_k)`` (k < N) and the soft rows ``Js_k dx~_k + s_k >= lo``,
    ``Js_k dx~_k - s_k <= hi`` (k >= 1), with the Jacobians of ``mpc.stage`` / ``mpc.terminal``
    at the guess rolled out from xhat with vbar, and the bounds of the condensed QP; ``s_k >= 0``
    as a bound. Cost: ``1/2 dx~_k' Q dx~_k`` with ``Q = diag(w_q, w_dq, 0, 0)`` (k < N), Q plus
    the terminal weight at N (taken from the condensed Hessian, where it is
    ``G_N' P_N G_N``), ``1/2 w_d4q |dv~_k|^2 + 1/2 w_s s_k^2``, and the condensed gradient on
    the inputs: the states are fixed by the inputs through the chain, so this is the condensed
    QP's objective, and z = (dv~, s) solves both. :meth:`check` verifies the rows and the
    Hessian against the condensed QP."""

    def __init__(self, mpc):
        n, N, dt = mpc.n, mpc.horizon, mpc.dt
        self.mpc, self.n, self.N = mpc, n, N
        self.ns = ns = mpc.n_soft
        T = N * dt
        self.sx = sx = np.concatenate([np.full(n, T**-j) for j in range(4)])
        self.sv = sv = T**-4
        A, B = chain_matrices(n, dt)
        self.A, self.B = A, B
        self.As, self.Bs = np.diag(1 / sx) @ A @ np.diag(sx), np.diag(1 / sx) @ B * sv
        nx4 = 4 * n
        # condensing matrices G_k (x~_k = G_k dv~), to recover the terminal weight and to check
        G = [np.zeros((nx4, n * N))]
        for k in range(N):
            Gk = self.As @ G[k]
            Gk[:, k * n:(k + 1) * n] += self.Bs
            G.append(Gk)
        self.G = G
        opt = mpc.options
        wq, wdq, wv = (np.broadcast_to(np.asarray(getattr(opt, w), dtype=float), (n,))
                       for w in ("weight_q", "weight_dq", "weight_d4q"))
        self.Q = np.diag(np.concatenate([wq, wdq, np.zeros(2 * n)]))
        self.wv, self.ws = np.array(wv), float(opt.slack_weight)
        nv = n * N
        Hvv = mpc.hessian[:nv, :nv] - np.diag(np.tile(self.wv, N))
        for k in range(1, N + 1):
            Hvv = Hvv - G[k].T @ self.Q @ G[k]
        GN = G[N]  # full row rank (the chain is controllable in N >= 4 steps)
        pinv = np.linalg.pinv(GN.T)
        self.P_N = P = pinv @ Hvv @ pinv.T
        self.P_N = 0.5 * (P + P.T)
        # Jacobians of the stage rows at the guess (physical units; scaled in :meth:`build`)
        # d = (d_l, d_m), the estimator's link- and motor-side disturbance torques (2n)
        x, v, d = ca.SX.sym("x", nx4), ca.SX.sym("v", n), ca.SX.sym("d", 2 * n)
        u, soft, _ = mpc.stage(x, v, d, np.zeros(mpc.stage.size_in("coef")))  # values only
        soft_N, _ = mpc.terminal(x, d, np.zeros(mpc.terminal.size_in("coef")))
        self._jac = ca.Function("stage_jac", [x, v, d],
                                [u, soft, ca.jacobian(u, x), ca.jacobian(u, v), ca.jacobian(soft, x)])
        self._jac_N = ca.Function("terminal_jac", [x, d], [soft_N, ca.jacobian(soft_N, x)])
        self.nx = [nx4] + [nx4 + 1] * N
        self.nu = [n + 1] * N + [0]
        self.ng = [n] + [n + 2 * ns] * (N - 1) + [2 * ns]
        self.n_var = sum(self.nx) + sum(self.nu)
        self.n_con = sum(self.nx[1:]) + sum(self.ng)
        self._layout()

    def _layout(self):
        """Offsets of x_k, u_k in the variables and of stage k's equalities and rows."""
        self.x_off, self.u_off, self.eq_off, self.row_off = [], [], [], []
        c = r = 0
        for k in range(self.N + 1):
            self.x_off.append(c)
            c += self.nx[k]
            self.u_off.append(c)
            c += self.nu[k]
            if k < self.N:
                self.eq_off.append(r)
                r += self.nx[k + 1]
            self.row_off.append(r)
            r += self.ng[k]

    def stages(self, xhat, vbar, d, qp: CondensedQP) -> list[dict]:
        """The stage blocks of one step (``qp`` is the condensed QP of the same step: its
        gradient and bounds), k = 0..N, in HPIPM's names: ``A, B`` (k < N; x_(k+1) = A x_k + B
        u_k), ``Q, R, q, r`` (cost 1/2 x'Qx + q'x + 1/2 u'Ru + r'u), ``C, D, lg, ug`` (rows
        lg <= C x_k + D u_k <= ug, +-inf for a missing side), ``idxbx, lbx, ubx`` (bounds on
        entries of x_k: the slack s_k >= 0)."""
        n, N, ns, nx4 = self.n, self.N, self.ns, 4 * self.n
        nv = n * N
        vbar = np.asarray(vbar, dtype=float)
        X = [np.asarray(xhat, dtype=float).ravel()]
        for k in range(N):
            X.append(self.A @ X[k] + self.B @ vbar[:, k])
        Sx = np.diag(self.sx)
        lo_s, hi_s = qp.lo[nv:nv + ns * N], qp.hi[nv:nv + ns * N]
        out = []
        for k in range(N + 1):
            nxk, nuk = self.nx[k], self.nu[k]
            st = {"Q": np.zeros((nxk, nxk)), "q": np.zeros(nxk), "R": np.zeros((nuk, nuk)),
                  "r": np.zeros(nuk), "C": np.zeros((self.ng[k], nxk)), "D": np.zeros((self.ng[k], nuk)),
                  "lg": np.zeros(self.ng[k]), "ug": np.zeros(self.ng[k]),
                  "idxbx": np.zeros(0, dtype=int), "lbx": np.zeros(0), "ubx": np.zeros(0)}
            if k >= 1:
                st["Q"][:nx4, :nx4] = self.Q + (self.P_N if k == N else 0.0)
                st["Q"][nx4, nx4] = self.ws
                st["idxbx"], st["lbx"], st["ubx"] = np.array([nx4]), np.zeros(1), np.full(1, np.inf)
            ro = 0
            if k < N:
                st["R"][:n, :n] = np.diag(self.wv)
                st["r"][:n] = qp.g[k * n:(k + 1) * n]
                st["r"][n] = qp.g[nv + k]  # linear cost of s_(k+1), carried by u_k
                st["A"] = np.zeros((self.nx[k + 1], nxk))
                st["A"][:nx4, :nx4] = self.As
                st["B"] = np.zeros((self.nx[k + 1], nuk))
                st["B"][:nx4, :n] = self.Bs
                st["B"][nx4, n] = 1.0
                _, _, Jux, Juv, Jsx = (np.array(o) for o in self._jac(X[k], vbar[:, k], d))
                st["C"][:n, :nx4] = Jux @ Sx
                st["D"][:n, :n] = Juv * self.sv
                st["lg"][:n], st["ug"][:n] = qp.lo[k * n:(k + 1) * n], qp.hi[k * n:(k + 1) * n]
                ro = n
            else:
                _, Jsx = (np.array(o) for o in self._jac_N(X[N], d))
            if k >= 1:
                J = Jsx @ Sx
                st["C"][ro:ro + ns, :nx4] = J
                st["C"][ro:ro + ns, nx4] = 1.0
                st["lg"][ro:ro + ns], st["ug"][ro:ro + ns] = lo_s[(k - 1) * ns:k * ns], np.inf
                st["C"][ro + ns:ro + 2 * ns, :nx4] = J
                st["C"][ro + ns:ro + 2 * ns, nx4] = -1.0
                st["lg"][ro + ns:ro + 2 * ns] = -np.inf
                st["ug"][ro + ns:ro + 2 * ns] = hi_s[(k - 1) * ns:k * ns]
            out.append(st)
        return out

    def build(self, xhat, vbar, d, qp: CondensedQP) -> dict:
        """The stage-wise QP of one step as one dense QP ``h, g, a, lba, uba, lbx, ubx`` in the
        order of CasADi's ``hpipm`` plugin (variables ``[x_0 u_0 x_1 ...]``; rows: the chain of
        stage k, then its rows); x_0 = 0 as bounds."""
        H = np.zeros((self.n_var, self.n_var))
        g = np.zeros(self.n_var)
        Am = np.zeros((self.n_con, self.n_var))
        lba, uba = np.zeros(self.n_con), np.zeros(self.n_con)
        lbx, ubx = np.full(self.n_var, -np.inf), np.full(self.n_var, np.inf)
        lbx[:self.nx[0]] = ubx[:self.nx[0]] = 0.0  # dx~_0 = 0: the guess starts at xhat
        for k, st in enumerate(self.stages(xhat, vbar, d, qp)):
            xo, uo, ro = self.x_off[k], self.u_off[k], self.row_off[k]
            nxk, nuk, ngk = self.nx[k], self.nu[k], self.ng[k]
            H[xo:xo + nxk, xo:xo + nxk] = st["Q"]
            H[uo:uo + nuk, uo:uo + nuk] = st["R"]
            g[xo:xo + nxk], g[uo:uo + nuk] = st["q"], st["r"]
            lbx[xo + st["idxbx"]], ubx[xo + st["idxbx"]] = st["lbx"], st["ubx"]
            if k < self.N:
                eo, nxn, xn = self.eq_off[k], self.nx[k + 1], self.x_off[k + 1]
                Am[eo:eo + nxn, xo:xo + nxk] = st["A"]
                Am[eo:eo + nxn, uo:uo + nuk] = st["B"]
                Am[eo:eo + nxn, xn:xn + nxn] = -np.eye(nxn)
            Am[ro:ro + ngk, xo:xo + nxk] = st["C"]
            Am[ro:ro + ngk, uo:uo + nuk] = st["D"]
            lba[ro:ro + ngk], uba[ro:ro + ngk] = st["lg"], st["ug"]
        return dict(h=H, g=g, a=Am, lba=lba, uba=uba, lbx=lbx, ubx=ubx)

    def structure(self) -> tuple[ca.Sparsity, ca.Sparsity]:
        """Sparsity of H and A for every step: block patterns (dense stage blocks)."""
        Hm = np.zeros((self.n_var, self.n_var), dtype=bool)
        Am = np.zeros((self.n_con, self.n_var), dtype=bool)
        n, nx4 = self.n, 4 * self.n
        for k in range(self.N + 1):
            xo, uo, ro = self.x_off[k], self.u_off[k], self.row_off[k]
            Hm[xo:xo + self.nx[k], xo:xo + self.nx[k]] = True
            Hm[uo:uo + self.nu[k], uo:uo + self.nu[k]] = True
            if k < self.N:
                eo, nxn = self.eq_off[k], self.nx[k + 1]
                Am[eo:eo + nxn, xo:uo + self.nu[k]] = True
                Am[eo:eo + nxn, self.x_off[k + 1]:self.x_off[k + 1] + nxn] = np.eye(nxn, dtype=bool)
                Am[ro:ro + n, xo:xo + nx4] = True
                Am[ro:ro + n, uo:uo + n] = True
            Am[self.row_off[k]:self.row_off[k] + self.ng[k], xo:xo + self.nx[k]] = True
        self._hmask, self._amask = Hm, Am
        return _sparsity(Hm), _sparsity(Am)

    def to_condensed(self, w: np.ndarray) -> np.ndarray:
        """z = (dv~_0..dv~_(N-1), s_1..s_N) from the stage-wise variables."""
        n, N = self.n, self.N
        dv = [w[self.u_off[k]:self.u_off[k] + n] for k in range(N)]
        s = [w[self.u_off[k] + n] for k in range(N)]
        return np.concatenate(dv + [np.array(s)])

    def check(self, xhat, vbar, d, qp: CondensedQP, tol: float = 1e-9) -> float:
        """Max relative difference between the condensed rows and Hessian and those of the
        stage-wise form eliminated through the chain; raises RuntimeError above ``tol``."""
        n, N, ns = self.n, self.N, self.ns
        nv = n * N
        sw = self.build(xhat, vbar, d, qp)
        A_c = qp.dense_rows()
        # the stage rows at dx~_k = G_k dv~, dv~_k, s_k
        A_s = np.zeros_like(A_c)
        for k in range(N + 1):
            xo, uo, ro = self.x_off[k], self.u_off[k], self.row_off[k]
            if k < N:
                A_s[k * n:(k + 1) * n, :nv] = sw["a"][ro:ro + n, xo:xo + 4 * n] @ self.G[k]
                A_s[k * n:(k + 1) * n, :nv] += np.hstack(
                    [np.zeros((n, k * n)), sw["a"][ro:ro + n, uo:uo + n], np.zeros((n, nv - (k + 1) * n))])
                ro += n
            if k >= 1:
                r0 = nv + (k - 1) * ns
                A_s[r0:r0 + ns, :nv] = sw["a"][ro:ro + ns, xo:xo + 4 * n] @ self.G[k]
        A_s[nv + ns * N:, :] = A_c[nv + ns * N:, :]  # the rows s_k >= 0 are bounds stage-wise
        err_a = np.max(np.abs(A_s - A_c)) / np.max(np.abs(A_c))
        Hv = np.diag(np.tile(self.wv, N)) + self.G[N].T @ self.P_N @ self.G[N]
        for k in range(1, N + 1):
            Hv = Hv + self.G[k].T @ self.Q @ self.G[k]
        err_h = np.max(np.abs(Hv - qp.H[:nv, :nv])) / np.max(np.abs(qp.H[:nv, :nv]))
        err = max(err_a, err_h)
        if err > tol:
            raise RuntimeError(f"stage-wise QP differs from the condensed one: rows {err_a:.2e}, "
                               f"Hessian {err_h:.2e}")
        return float(err)


def _sparsity(mask: np.ndarray) -> ca.Sparsity:
    rows, cols = np.nonzero(mask.T)  # CCS: column by column of mask
    colind = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=mask.shape[1]))])
    return ca.Sparsity(mask.shape[0], mask.shape[1], colind.tolist(), cols.tolist())


def _dm(mask: np.ndarray, sp: ca.Sparsity, M: np.ndarray) -> ca.DM:
    """M on the sparsity of ``mask`` (CCS order: column by column, rows increasing)."""
    extra = (M != 0) & ~mask
    if np.any(extra):
        raise RuntimeError("a value outside the stage-wise structure")
    return ca.DM(sp, M.T[mask.T])


# -- the solvers ---------------------------------------------------------------------------
@dataclass
class Solution:
    z: np.ndarray
    iterations: int
    ok: bool
    status: str
    solver_time: float | None = None  # the solver's own time [s] where it reports one


class Solvers:
    """Each solver set up once for the QPs of one MPC; ``prepare(name, qp, extra)`` returns a
    zero-argument callable that solves one QP (the timed part) and a function that turns its
    output into a :class:`Solution`. Conversions of the QP data into a solver's form are done
    in ``prepare``, outside the timed call."""

    names = ("dualqp", "daqp", "quadprog", "hpipm", "hpipm_casadi", "casadi_daqp")

    def __init__(self, mpc, qp0: CondensedQP, stagewise: StageWiseQP | None = None):
        self.dual = DualQP(qp0.nz, qp0.colind, qp0.row, qp0.slack)
        self.mpc = mpc
        self.sw = stagewise
        if stagewise is not None:
            hsp, asp = stagewise.structure()
            self._hsp, self._asp = hsp, asp
            opts = {"N": stagewise.N, "nx": stagewise.nx, "nu": stagewise.nu, "ng": stagewise.ng,
                    "error_on_fail": False,
                    "hpipm": {"mode": HPIPM_MODE, "iter_max": HPIPM_ITER_MAX,
                              "res_g_max": HPIPM_TOL["tol_stat"], "res_b_max": HPIPM_TOL["tol_eq"],
                              "res_d_max": HPIPM_TOL["tol_ineq"], "res_m_max": HPIPM_TOL["tol_comp"]}}
            self.hpipm_casadi = ca.conic("hpipm_stagewise", "hpipm", {"h": hsp, "a": asp}, opts)
            # x_0 = 0 is eliminated (nx_0 = 0) and only the slacks are bounded
            self.hpipm = HPIPM([0] + stagewise.nx[1:], stagewise.nu, [0] + [1] * stagewise.N,
                               stagewise.ng, HPIPM_MODE, iter_max=HPIPM_ITER_MAX, **HPIPM_TOL)
        if mpc is not None:
            a_sp = mpc.reference_qp_data.sparsity_out("a")
            self.casadi_daqp = ca.conic(
                "casadi_daqp", "daqp", {"h": ca.DM(mpc.hessian).sparsity(), "a": a_sp},
                {"error_on_fail": False,
                 "daqp": {"primal_tol": TOL, "dual_tol": 1e-12, "iter_limit": MAX_ITER}})

    def prepare(self, name: str, qp: CondensedQP, step=None):
        if name == "dualqp":
            def call():
                return self.dual.solve(qp.J0, qp.g, qp.val, qp.lo, qp.hi, max_iter=MAX_ITER, tol=TOL)

            def result(r):
                return Solution(r.z, r.iterations, r.status == 0, r.message)
            return call, result
        if name == "daqp":
            import daqp

            C, lower, upper = one_sided(qp)
            H, g = np.ascontiguousarray(qp.H), np.ascontiguousarray(qp.g)
            C = np.ascontiguousarray(C)
            sense = np.zeros(len(lower), dtype=np.int32)

            def call():
                return daqp.solve(H, g, C, upper, lower, sense, primal_tol=TOL, dual_tol=1e-12,
                                  iter_limit=MAX_ITER)

            def result(r):
                x, _, flag, info = r
                return Solution(np.asarray(x), int(info["iterations"]), flag == 1, f"exitflag {flag}",
                                info["setup_time"] + info["solve_time"])
            return call, result
        if name == "quadprog":
            import quadprog

            C, lower, upper = one_sided(qp)
            lo_f, hi_f = np.isfinite(lower), np.isfinite(upper)
            Cq = np.ascontiguousarray(np.vstack([C[lo_f], -C[hi_f]]).T)
            b = np.concatenate([lower[lo_f], -upper[hi_f]])
            J0, a = np.ascontiguousarray(qp.J0), -qp.g

            def call():
                try:
                    return quadprog.solve_qp(J0, a, Cq, b, 0, True)
                except ValueError as exc:  # quadprog reports failure by raising
                    return exc

            def result(r):
                if isinstance(r, Exception):
                    return Solution(np.full(qp.nz, np.nan), -1, False, str(r))
                return Solution(r[0], int(r[3][0]), True, "ok")
            return call, result
        if name == "hpipm":
            stages = self.sw.stages(*step, qp)
            first = dict(stages[0])
            first.update(A=first["A"][:, :0], C=first["C"][:, :0], Q=np.zeros((0, 0)), q=np.zeros(0))
            stages[0] = first
            h, sw = self.hpipm, self.sw

            def call():
                h.set_stages(stages)  # copying the data in is part of every solve
                t0 = time.perf_counter()
                status = h.solve()
                return status, time.perf_counter() - t0

            def result(r):
                status, t_solve = r
                w = [h.u(k) for k in range(sw.N)]
                z = np.concatenate([u[:sw.n] for u in w] + [np.array([u[sw.n] for u in w])])
                return Solution(z, h.iterations, status == 0, STATUS_HPIPM.get(status, str(status)), t_solve)
            return call, result
        if name == "hpipm_casadi":
            xhat, vbar, d = step
            sw = self.sw.build(xhat, vbar, d, qp)
            args = {"h": _dm(self.sw._hmask, self._hsp, sw["h"]), "g": ca.DM(sw["g"]),
                    "a": _dm(self.sw._amask, self._asp, sw["a"]), "lba": ca.DM(sw["lba"]),
                    "uba": ca.DM(sw["uba"]), "lbx": ca.DM(sw["lbx"]), "ubx": ca.DM(sw["ubx"])}

            def call():
                return self.hpipm_casadi(**args)

            def result(r):
                st = self.hpipm_casadi.stats()
                return Solution(self.sw.to_condensed(np.array(r["x"]).ravel()), int(st["iter_count"]),
                                bool(st["success"]), f"return_status {st['return_status']}",
                                float(st["t_wall_solver"]))
            return call, result
        if name == "casadi_daqp":
            m = self.mpc
            at = ca.DM(m.qp_data.sparsity_out("at"), qp.val)
            a, lba, uba = m.reference_qp_data(at, qp.lo, qp.hi)
            args = {"h": ca.DM(m.hessian), "g": ca.DM(qp.g), "a": a, "lba": lba, "uba": uba,
                    "lbx": ca.DM(m.lbx), "ubx": ca.DM(m.ubx)}

            def call():
                return self.casadi_daqp(**args)

            def result(r):
                st = self.casadi_daqp.stats()
                return Solution(np.array(r["x"]).ravel(), int(st.get("iter_count", -1)),
                                bool(st["success"]), str(st.get("return_status", "")))
            return call, result
        raise ValueError(f"unknown solver {name!r}; choose from {self.names}")


def _time(call, repeats: int) -> tuple[float, object]:
    times, out = [], None
    gc.disable()
    try:
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = call()
            times.append(time.perf_counter() - t0)
    finally:
        gc.enable()
    return float(np.median(times)), out


# -- capture -------------------------------------------------------------------------------
class _RecordingMPC:
    """The controller's TrackingMPC with ``qp_data`` recording its arguments."""

    def __init__(self, mpc):
        self._mpc = mpc
        self.calls = []

    def __getattr__(self, name):
        return getattr(self._mpc, name)

    def qp_data(self, xhat, vbar, qref, d):
        self.calls.append(tuple(np.array(a, dtype=float) for a in (xhat, vbar, qref, d)))
        return self._mpc.qp_data(xhat, vbar, qref, d)


def capture(path: Path = CAPTURE, t_final: float = T_FINAL) -> dict:
    """Run the Panda closed loops of :data:`REGIMES` with the Python controller and store the
    arguments of every QP (module docstring); returns the arrays written."""
    from ocp.mpc import MPCController, closed_loop
    from ocp.mpc.panda import FLANGE_OFFSET, minimum_time_reference, mismatched_plant, panda_tracking_mpc

    mpc = panda_tracking_mpc(move_blocks=None)  # the per-sample QP (160 variables) of the tables
    plant = mismatched_plant(mpc.robot, mpc.sea, payload=pc.Payload(PAYLOAD, FLANGE_OFFSET),
                             stiffness_error=STIFFNESS_ERROR)
    ref = minimum_time_reference()
    out = {k: [] for k in ("xhat", "vbar", "qref", "d", "regime", "t", "controller_status")}
    for regime, noise in REGIMES:
        rec = _RecordingMPC(mpc)
        ctrl = MPCController(mpc)
        ctrl.mpc = rec
        t0 = time.perf_counter()
        res = closed_loop(ctrl, plant, ref, t_final, mpc.dt, noise=noise)
        if len(rec.calls) != len(res.step_t):
            raise RuntimeError(f"{len(rec.calls)} QPs recorded in {len(res.step_t)} steps")
        for (xhat, vbar, qref, d), t, st in zip(rec.calls, res.step_t, res.status):
            for key, value in (("xhat", xhat.ravel()), ("vbar", vbar), ("qref", qref), ("d", d.ravel()),
                               ("regime", regime), ("t", t), ("controller_status", st)):
                out[key].append(value)
        fails = int(np.sum(res.status != 0))
        print(f"captured {regime}: {len(rec.calls)} QPs in {time.perf_counter() - t0:.0f} s, "
              f"{fails} steps not OK")
    arrays = {k: np.array(v) for k, v in out.items()}
    np.savez_compressed(path, **arrays,
                        setup=json.dumps({"payload_kg": PAYLOAD, "stiffness_error": STIFFNESS_ERROR,
                                          "t_final_s": t_final, "regimes": dict(REGIMES),
                                          "reference": "ocp.mpc.panda.minimum_time_reference()"}))
    print(f"wrote {path}")
    return arrays


def captured_steps(path: Path = CAPTURE):
    f = np.load(path)
    return [dict(xhat=f["xhat"][i], vbar=f["vbar"][i], qref=f["qref"][i], d=f["d"][i],
                 regime=str(f["regime"][i]), t=float(f["t"][i]),
                 controller_status=int(f["controller_status"][i])) for i in range(len(f["t"]))]


# -- the benchmark -------------------------------------------------------------------------
def solve_all(mpc, steps, repeats: int, names=Solvers.names) -> list[dict]:
    """Every solver on every captured QP: check against dualqp, then time (module docstring)."""
    qps = [condensed_qp(mpc, s["xhat"], s["vbar"], s["qref"], s["d"]) for s in steps]
    sw = StageWiseQP(mpc)
    check = max(sw.check(s["xhat"], s["vbar"], s["d"], qp) for s, qp in zip(steps, qps))
    print(f"stage-wise form = condensed form to {check:.1e} (rows and Hessian, all QPs)")
    solvers = Solvers(mpc, qps[0], sw)
    records = []
    for i, (s, qp) in enumerate(zip(steps, qps)):
        rec = {"index": i, "regime": s["regime"], "t": s["t"], "controller_status": s["controller_status"]}
        z_ref = None
        for name in names:
            call, result = solvers.prepare(name, qp, (s["xhat"], s["vbar"], s["d"]))
            t0 = time.perf_counter()
            sol = result(call())  # the solution is checked before any time is taken
            t_first = time.perf_counter() - t0
            if name == "dualqp":
                z_ref = sol.z
                lam = solvers.dual.solve(qp.J0, qp.g, qp.val, qp.lo, qp.hi, MAX_ITER, TOL).lam
                rec["n_active"] = int(np.sum(lam != 0))
            diff = relative_difference(sol.z, z_ref) if np.all(np.isfinite(sol.z)) else float("nan")
            t, out = _time(call, 1 if t_first > SLOW else repeats)
            own = result(out).solver_time
            rec[name] = {"time_s": t, "solver_time_s": own, "iterations": sol.iterations, "ok": sol.ok,
                         "status": sol.status, "rel_diff_z": diff,
                         "agrees": bool(diff <= AGREEMENT)}
        records.append(rec)
        if i % 20 == 0:
            print(f"  {i}/{len(qps)} {s['regime']} t={s['t']:.2f} active={rec['n_active']} "
                  + " ".join(f"{n}={rec[n]['time_s'] * 1e3:.2f}ms" for n in names))
    return records


def _groups(records):
    return {"nominal": [r for r in records if r["regime"] == "nominal"],
            "noisy": [r for r in records if r["regime"] == "noisy"],
            f"<= {MANY_ACTIVE} active rows": [r for r in records if r["n_active"] <= MANY_ACTIVE],
            f"> {MANY_ACTIVE} active rows": [r for r in records if r["n_active"] > MANY_ACTIVE]}


def summarise(records, names=Solvers.names) -> dict:
    out = {}
    for group, rs in _groups(records).items():
        if not rs:
            continue
        g = {"qps": len(rs), "active_rows_median": float(np.median([r["n_active"] for r in rs])),
             "active_rows_max": int(max(r["n_active"] for r in rs))}
        for name in names:
            t = np.array([r[name]["time_s"] for r in rs]) * 1e3
            it = np.array([r[name]["iterations"] for r in rs])
            d = np.array([r[name]["rel_diff_z"] for r in rs])
            own = [r[name]["solver_time_s"] for r in rs if r[name]["solver_time_s"] is not None]
            g[name] = {"median_ms": float(np.median(t)), "max_ms": float(np.max(t)),
                       "median_iterations": float(np.median(it)), "max_iterations": int(np.max(it)),
                       "failed": int(sum(not r[name]["ok"] for r in rs)),
                       "disagree": int(sum(not r[name]["agrees"] for r in rs)),
                       "max_rel_diff_z": float(np.nanmax(d)) if np.any(np.isfinite(d)) else None}
            if own:
                g[name]["solver_only_median_ms"] = float(np.median(own) * 1e3)
                g[name]["solver_only_max_ms"] = float(np.max(own) * 1e3)
            if name == "dualqp":
                g[name]["over_controller_cap"] = int(np.sum(it > 200))
        out[group] = g
    return out


LABELS = {"dualqp": "dualqp (ours, ctypes)", "daqp": "DAQP (`daqp.solve`)",
          "quadprog": "quadprog (J0 given)", "hpipm": "HPIPM (stage-wise, ctypes)",
          "hpipm_casadi": "HPIPM (stage-wise, CasADi plugin)",
          "casadi_daqp": "DAQP through CasADi"}


def markdown(summary: dict, meta: dict) -> str:
    lines = ["# QP solvers on the Panda MPC's captured QPs", "",
             f"`{meta['command']}` on {meta['machine']}; {meta['qps']} QPs "
             f"({meta['nz']} variables, {meta['m']} two-sided rows), medians of {meta['repeats']} "
             "cold solves per QP; rel. diff = max |z - z_dualqp| / max |z_dualqp|.", ""]
    for group, g in summary.items():
        lines += [f"## {group}: {g['qps']} QPs, active rows median {g['active_rows_median']:.0f}, "
                  f"max {g['active_rows_max']}", "",
                  "| solver | median ms | max ms | solver-only median / max ms | iterations median / max "
                  "| not converged | > 1e-6 apart | max rel. diff z |",
                  "|---|---|---|---|---|---|---|---|"]
        for name in Solvers.names:
            s = g[name]
            own = (f"{s['solver_only_median_ms']:.3f} / {s['solver_only_max_ms']:.2f}"
                   if "solver_only_median_ms" in s else "")
            diff = s["max_rel_diff_z"]
            diff = "" if name == "dualqp" else ("n/a" if diff is None else f"{diff:.1e}")
            lines.append(f"| {LABELS[name]} | {s['median_ms']:.3f} | {s['max_ms']:.2f} | {own} | "
                         f"{s['median_iterations']:.0f} / {s['max_iterations']} | {s['failed']} | "
                         f"{s['disagree']} | {diff} |")
        lines += ["", f"dualqp needed more than the controller's 200 iterations on "
                  f"{g['dualqp']['over_controller_cap']} of these QPs.", ""]
    return "\n".join(lines)


def write_test_data(mpc, steps, records, path: Path = TEST_DATA) -> None:
    """The QPs of the CI test: the nominal QPs with the fewest and the most active rows, the noisy
    one with the most active rows, and the two noisy ones with the most active rows on which
    DAQP converged to dualqp's solution (``daqp_reference``: DAQP reports infeasible or stops
    apart on some of the hardest, where dualqp's solution satisfies the KKT conditions and
    quadprog agrees with it)."""
    nominal = sorted((r for r in records if r["regime"] == "nominal"), key=lambda r: r["n_active"])
    noisy = sorted((r for r in records if r["regime"] == "noisy" and r["dualqp"]["ok"]),
                   key=lambda r: r["n_active"])
    daqp_ok = [r for r in noisy if r["daqp"]["ok"] and r["daqp"]["rel_diff_z"] <= 1e-9]
    picks = [nominal[0], nominal[-1], noisy[-1]]
    picks += [r for r in daqp_ok if r is not noisy[-1]][-2:]
    qps = [condensed_qp(mpc, **{k: steps[r["index"]][k] for k in ("xhat", "vbar", "qref", "d")})
           for r in picks]
    labels = [f"{r['regime']} t={r['t']:.2f} s, {r['n_active']} active rows" for r in picks]
    path.parent.mkdir(parents=True, exist_ok=True)
    save_qps(path, qps, labels, daqp_reference=[r in daqp_ok or r["regime"] == "nominal" for r in picks])
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB): " + "; ".join(labels))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--capture", action="store_true",
                        help="run the closed loops first and rewrite the capture")
    parser.add_argument("--repeats", type=int, default=5, help="timed solves per QP and solver")
    parser.add_argument("--limit", type=int, default=0, help="only every k-th QP (quick look)")
    parser.add_argument("--test-data", action="store_true",
                        help="only rewrite the CI test's QPs from the capture and the last results")
    args = parser.parse_args(argv)
    from ocp.mpc.panda import panda_tracking_mpc

    if args.capture:
        capture()
    steps = captured_steps()
    if args.limit:
        steps = steps[::args.limit]
    mpc = panda_tracking_mpc(move_blocks=None)  # the per-sample QP (160 variables) of the tables
    if args.test_data:
        write_test_data(mpc, steps, json.loads((RESULTS / "qp_solvers.json").read_text())["qps"])
        return {}
    records = solve_all(mpc, steps, args.repeats)
    summary = summarise(records)
    qp0 = condensed_qp(mpc, steps[0]["xhat"], steps[0]["vbar"], steps[0]["qref"], steps[0]["d"])
    meta = {"command": "nice python -m benchmarks.qp_solvers" + (f" --repeats {args.repeats}"
                                                                 if args.repeats != 5 else ""),
            "machine": f"{platform.machine()}, {platform.python_version()}, casadi {ca.__version__}",
            "qps": len(records), "nz": qp0.nz, "m": qp0.m, "repeats": args.repeats,
            "tolerance": TOL, "agreement_required": AGREEMENT,
            "setup": {"payload_kg": PAYLOAD, "stiffness_error": STIFFNESS_ERROR, "t_final_s": T_FINAL,
                      "regimes": dict(REGIMES)}}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "qp_solvers.json").write_text(json.dumps({"meta": meta, "summary": summary,
                                                         "qps": records}, indent=1) + "\n")
    md = markdown(summary, meta)
    (RESULTS / "qp_solvers.md").write_text(md + "\n")
    print(md)
    return summary


if __name__ == "__main__":
    main()
