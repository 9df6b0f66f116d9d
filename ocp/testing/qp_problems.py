"""QPs of the embedded MPC's form with known solutions: the problems of the dualqp tests and
benchmark, and CasADi's ``qrqp`` as an independent oracle for them.

Each QP is ``min 1/2 z'Hz + g'z  s.t.  lo_i - s_sigma(i) <= a_i' z <= hi_i + s_sigma(i)`` (the
form of :mod:`ocp.mpc.dualqp`). :func:`random_qp` plants a solution: it picks an active set and
multipliers first and builds g and the bounds so that they satisfy the KKT conditions, so the
optimum is known without any solver.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass
class QP:
    """min 1/2 z'Hz + g'z s.t. lo - s_sigma <= A z <= hi + s_sigma (dense A for the oracles)."""

    H: np.ndarray
    J0: np.ndarray
    g: np.ndarray
    A: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    slack: np.ndarray  # (m,) slack variable index or -1
    z_star: np.ndarray | None = None  # planted solution, when known


def inverse_factor(H: np.ndarray) -> np.ndarray:
    """J0 = L^{-T} for H = L L', so that H^{-1} = J0 J0'."""
    L = np.linalg.cholesky(H)
    return np.linalg.inv(L).T


def random_spd(nv: int, rng: np.random.Generator, cond: float = 1e3) -> np.ndarray:
    Q, _ = np.linalg.qr(rng.standard_normal((nv, nv)))
    return (Q * np.logspace(0, np.log10(cond), nv)) @ Q.T


def sparse_rows(m: int, nv: int, rng: np.random.Generator, nnz_range=(1, 8), cols=None) -> np.ndarray:
    cols = np.arange(nv) if cols is None else np.asarray(cols)
    A = np.zeros((m, nv))
    for i in range(m):
        k = min(int(rng.integers(nnz_range[0], nnz_range[1] + 1)), len(cols))
        A[i, rng.choice(cols, size=k, replace=False)] = rng.standard_normal(k)
    return A


def random_qp(nv: int, m: int, seed: int, n_active: int = 5, n_slack: int = 0, soft_fraction: float = 0.3,
              one_sided: float = 0.2, equality: float = 0.0, duplicates: int = 0, dependent: int = 0,
              zero_rows: int = 0, gap: tuple[float, float] = (0.05, 1.0), z_scale: float = 1.0) -> QP:
    """A QP with a planted optimum z*: sides are made active at z* with multipliers > 0 and
    g = -H z* + sum lam n, every other side strictly satisfied (by a gap drawn from ``gap``).

    The last ``n_slack`` variables are slacks (>= 0 rows appended, active where s* = 0); a
    ``soft_fraction`` of the other rows get a random slack. ``duplicates`` rows are copies of
    active rows, ``dependent`` rows sums of two active rows (tight at z*: degenerate),
    ``zero_rows`` are empty rows with lo <= 0 <= hi, ``equality`` a fraction of lo == hi rows.
    z* ~ ``z_scale`` N(0, I): a small z* with wide gaps keeps z = 0 feasible, as in an MPC step
    (qrqp, which starts from z = 0, cycles on QPs whose feasible set is far from its start).
    """
    rng = np.random.default_rng(seed)
    H = random_spd(nv, rng)
    nx = nv - n_slack
    A = sparse_rows(m, nv, rng, cols=np.arange(nx))
    slack = -np.ones(m, dtype=int)
    if n_slack:
        soft = rng.random(m) < soft_fraction
        slack[soft] = nx + rng.integers(0, n_slack, soft.sum())
    z = z_scale * rng.standard_normal(nv)
    if n_slack:
        z[nx:] = np.where(rng.random(n_slack) < 0.5, 0.0, rng.uniform(0.1, 1.0, n_slack))
    sval = np.where(slack >= 0, z[np.maximum(slack, 0)], 0.0)
    az = A @ z
    lo = az + sval - rng.uniform(*gap, m)
    hi = az - sval + rng.uniform(*gap, m)
    lo[rng.random(m) < one_sided / 2] = -np.inf
    hi[rng.random(m) < one_sided / 2] = np.inf
    lam = np.zeros(m)
    act = rng.choice(m, size=n_active, replace=False)
    for i in act:
        if rng.random() < 0.5:
            lo[i] = az[i] + sval[i]
            lam[i] = rng.uniform(0.5, 2.0)
        else:
            hi[i] = az[i] - sval[i]
            lam[i] = -rng.uniform(0.5, 2.0)
    eq = np.flatnonzero((rng.random(m) < equality) & (slack < 0))
    for i in eq:  # hard equality rows, active at z* with a multiplier of either sign
        lo[i] = hi[i] = az[i]
        lam[i] = rng.uniform(-2.0, 2.0)
    extra_A, extra = [], []
    for _ in range(duplicates):
        i = rng.choice(act)
        extra_A.append(A[i])
        extra.append((lo[i], hi[i], slack[i], 0.0))
    for _ in range(dependent):
        i, j = rng.choice(act, 2, replace=False)
        a = A[i] + A[j]
        v = a @ z
        side = rng.random() < 0.5
        extra_A.append(a)
        extra.append((v, np.inf, -1, 0.0) if side else (-np.inf, v, -1, 0.0))
    for _ in range(zero_rows):
        extra_A.append(np.zeros(nv))
        extra.append((-rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0), -1, 0.0))
    for k in range(n_slack):  # s_k >= 0
        e = np.zeros(nv)
        e[nx + k] = 1.0
        extra_A.append(e)
        extra.append((0.0, np.inf, -1, rng.uniform(0.1, 1.0) if z[nx + k] == 0.0 else 0.0))
    if extra_A:
        A = np.vstack([A, np.array(extra_A)])
        ex = np.array(extra, dtype=float)
        lo = np.concatenate([lo, ex[:, 0]])
        hi = np.concatenate([hi, ex[:, 1]])
        slack = np.concatenate([slack, ex[:, 2].astype(int)])
        lam = np.concatenate([lam, ex[:, 3]])
    # stationarity at z*: H z + g = sum_i lam_i a_i + |lam_i| e_sigma(i)
    grad = A.T @ lam
    for i in np.flatnonzero((slack >= 0) & (lam != 0)):
        grad[slack[i]] += abs(lam[i])
    g = grad - H @ z
    return QP(H, inverse_factor(H), g, A, lo, hi, slack, z)


def free_qp(nv: int, m: int, seed: int, g_scale: float = 3.0) -> QP:
    """A QP without planted solution: random g, rows around a feasible point (0), two-sided."""
    rng = np.random.default_rng(seed)
    H = random_spd(nv, rng)
    A = sparse_rows(m, nv, rng)
    lo = -rng.uniform(0.2, 2.0, m)
    hi = rng.uniform(0.2, 2.0, m)
    g = g_scale * rng.standard_normal(nv)
    return QP(H, inverse_factor(H), g, A, lo, hi, -np.ones(m, dtype=int))


def qrqp_rows(qp: QP):
    """The QP in conic form lba <= C z <= uba: a soft row i gives the two rows
    (a_i + e_sigma)' z >= lo_i and (a_i - e_sigma)' z <= hi_i."""
    rows, lba, uba = [], [], []
    for i, a in enumerate(qp.A):
        s = qp.slack[i]
        if s < 0:
            rows.append(a)
            lba.append(qp.lo[i])
            uba.append(qp.hi[i])
            continue
        e = np.zeros_like(a)
        e[s] = 1.0
        rows += [a + e, a - e]
        lba += [qp.lo[i], -np.inf]
        uba += [np.inf, qp.hi[i]]
    return np.array(rows), np.array(lba), np.array(uba)


def qrqp_solver(qp: QP, C: np.ndarray) -> ca.Function:
    opts = {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False,
            "max_iter": 2000, "constr_viol_tol": 1e-10, "dual_inf_tol": 1e-10}
    sp = {"h": ca.sparsify(ca.DM(qp.H)).sparsity(), "a": ca.sparsify(ca.DM(C)).sparsity()}
    return ca.conic("qp", "qrqp", sp, opts)


def solve_qrqp(qp: QP) -> tuple[np.ndarray, dict]:
    """CasADi qrqp's solution z and stats (raises RuntimeError if qrqp does not succeed)."""
    C, lba, uba = qrqp_rows(qp)
    S = qrqp_solver(qp, C)
    sol = S(h=ca.sparsify(ca.DM(qp.H)), g=qp.g, a=ca.sparsify(ca.DM(C)), lba=lba, uba=uba)
    st = S.stats()
    if not st["success"]:
        raise RuntimeError(f"qrqp failed: {st['return_status']}")
    return np.array(sol["x"]).ravel(), st


#: the kinds of planted QP of the solver tests and the warm-start benchmark: random_qp arguments
PLANTED = {
    "tiny": dict(nv=5, m=8, n_active=2),
    "small_two_sided": dict(nv=20, m=60, n_active=8, one_sided=0.0),
    "one_sided": dict(nv=30, m=90, n_active=10, one_sided=1.0),
    "slack_rows": dict(nv=40, m=150, n_active=15, n_slack=6, soft_fraction=0.5),
    "shared_slack": dict(nv=30, m=120, n_active=12, n_slack=1, soft_fraction=0.6),
    "duplicated_rows": dict(nv=30, m=80, n_active=10, duplicates=10),
    "dependent_active": dict(nv=30, m=80, n_active=12, dependent=10, duplicates=4),
    "equality_rows": dict(nv=30, m=80, n_active=6, equality=0.2),
    "zero_rows": dict(nv=20, m=40, n_active=5, zero_rows=5),
    "many_active": dict(nv=60, m=200, n_active=55),
    "fully_active": dict(nv=40, m=100, n_active=40, dependent=5),
    "mpc_size": dict(nv=160, m=700, n_active=8, n_slack=20),
    "mpc_size_many_active": dict(nv=160, m=700, n_active=60, n_slack=20, dependent=5),
}
