"""The condensed QPs the embedded MPC's C solver takes (``ocp/mpc/c/dualqp.c``), stored and
loaded: the captured Panda QPs of the QP-solver test and benchmark (a fixture, not the API)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class CondensedQP:
    """One condensed QP in the C solver's form (``ocp/mpc/c/dualqp.c``):
    min 1/2 z'Hz + g'z s.t. ``lo_i - s <= a_i'z <= hi_i + s`` with s = z[slack[i]] (none for
    slack[i] = -1); the rows a_i are the columns of A' in CCS (``colind``, ``row``, ``val``);
    ``J0`` with ``H^-1 = J0 J0'``."""

    H: np.ndarray
    J0: np.ndarray
    g: np.ndarray
    colind: np.ndarray
    row: np.ndarray
    val: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    slack: np.ndarray

    @property
    def nz(self) -> int:
        return self.H.shape[0]

    @property
    def m(self) -> int:
        return len(self.colind) - 1

    def dense_rows(self) -> np.ndarray:
        """The rows a_i as a dense (m, nz) matrix."""
        A = np.zeros((self.m, self.nz))
        for i in range(self.m):
            s = slice(self.colind[i], self.colind[i + 1])
            A[i, self.row[s]] = self.val[s]
        return A


def one_sided(qp: CondensedQP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows of ``qp`` as ``lower <= C z <= upper`` without slack variables inside a row:
    a hard row as it is, a soft row as the two rows ``a'z + s >= lo`` and ``a'z - s <= hi``
    (the form of ``TrackingMPC.reference_qp_data``), each divided by its norm so that a
    solver's primal tolerance is, as dualqp's, the distance of z to the row's half-space.
    Returns ``(C (m1, nz), lower (m1), upper (m1))`` with +-inf for a missing side."""
    A = qp.dense_rows()
    rows, lower, upper = [], [], []
    for i in range(qp.m):
        if qp.slack[i] < 0:
            rows.append(A[i])
            lower.append(qp.lo[i])
            upper.append(qp.hi[i])
            continue
        e = np.zeros(qp.nz)
        e[qp.slack[i]] = 1.0
        if np.isfinite(qp.lo[i]):
            rows.append(A[i] + e)
            lower.append(qp.lo[i])
            upper.append(np.inf)
        if np.isfinite(qp.hi[i]):
            rows.append(A[i] - e)
            lower.append(-np.inf)
            upper.append(qp.hi[i])
    C, lower, upper = np.array(rows), np.array(lower), np.array(upper)
    norm = np.linalg.norm(C, axis=1)
    scale = np.where(norm > 0, 1 / np.where(norm > 0, norm, 1), 1.0)
    return C * scale[:, None], lower * scale, upper * scale


def save_qps(path: Path, qps: list[CondensedQP], labels: list[str], **flags) -> None:
    """Write QPs of one MPC (same H, J0, sparsity, slacks) to a compressed npz, with per-QP
    boolean ``flags``."""
    q0 = qps[0]
    np.savez_compressed(path, H=q0.H, J0=q0.J0, colind=q0.colind, row=q0.row, slack=q0.slack,
                        g=np.array([q.g for q in qps]), val=np.array([q.val for q in qps]),
                        lo=np.array([q.lo for q in qps]), hi=np.array([q.hi for q in qps]),
                        label=np.array(labels), **{k: np.array(v, dtype=bool) for k, v in flags.items()})


def load_qps(path: Path) -> tuple[list[CondensedQP], list[str], dict]:
    """The QPs, labels and per-QP flags that :func:`save_qps` wrote."""
    f = np.load(path)
    qps = [CondensedQP(f["H"], f["J0"], f["g"][i], f["colind"], f["row"], f["val"][i], f["lo"][i],
                       f["hi"][i], f["slack"]) for i in range(len(f["g"]))]
    known = {"H", "J0", "colind", "row", "slack", "g", "val", "lo", "hi", "label"}
    flags = {k: [bool(b) for b in f[k]] for k in f.files if k not in known}
    return qps, [str(s) for s in f["label"]], flags


def relative_difference(z: np.ndarray, z_ref: np.ndarray) -> float:
    """``max |z - z_ref| / max |z_ref|`` (infinity norms)."""
    return float(np.max(np.abs(z - z_ref)) / max(np.max(np.abs(z_ref)), 1e-300))
