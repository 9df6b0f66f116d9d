"""The paper's validation (Sect. 4.1, Figs. 3-5): tau, tau', tau'' of the Panda along Müller's
test motion q_i = A_i cos(w_i t), t in [0, 5] s, by four independent routes:

* PGA: ``pga_casadi.inverse_dynamics`` (the library);
* POE: Müller's spatial-twist algorithm (``pga_casadi.baselines.poe``);
* Pinocchio: ``pin.rnea`` for tau and ``computeRNEADerivatives`` with the chain rule
  ``tau' = dtau/dq q' + dtau/dv q'' + M q'''`` for tau';
* finite differences in time of Pinocchio's tau (central, step h).

Run:  python examples/paper_validation.py [--no-gravity] [--samples 501] [--out results/paper_validation]

Writes paper_tau.png, paper_dtau.png, paper_ddtau.png (all seven joints; markers at the paper's
31 samples) and paper_errors.png into ``--out``, and prints the largest disagreements.
Müller's own script leaves gravity out; ``--no-gravity`` does the same.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pinocchio as pin

import pga_casadi as pc
from pga_casadi.baselines.poe import poe_inverse_dynamics
from pga_casadi.trajectories import cosine_motion

# The paper's test data (docs/reference/paper-test-data.md): Müller's motion on [0, 5] s, of
# which the paper compares 31 samples.
DURATION = 5.0
PAPER_SAMPLES = 31


def motion(t: np.ndarray, k: int) -> np.ndarray:
    """k-th time derivative of q_i = A_i cos(w_i t), shape (len(t), 7)."""
    t = np.atleast_1d(t)[:, None]
    return cosine_motion(t, k + 1)[k]


def casadi_route(f, t: np.ndarray) -> list:
    """[tau, tau', tau''] (each (len(t), 7)) from a casadi Function, evaluated in one map."""
    F = f.map(len(t))
    out = F(*[motion(t, k).T for k in range(5)])
    return [np.array(v).T for v in out]


def pinocchio_route(model, t: np.ndarray) -> list:
    data = model.createData()
    tau, dtau = [], []
    for k in range(len(t)):
        q, dq, ddq, d3q = (motion(t[k], j)[0] for j in range(4))
        tau.append(pin.rnea(model, data, q, dq, ddq).copy())
        dq_, dv_, M = pin.computeRNEADerivatives(model, data, q, dq, ddq)
        M = np.triu(M) + np.triu(M, 1).T  # Pinocchio fills the upper triangle
        dtau.append(dq_ @ dq + dv_ @ ddq + M @ d3q)
    return [np.array(tau), np.array(dtau)]


def finite_difference_route(model, t: np.ndarray, h: float = 1e-3) -> list:
    """tau' and tau'' by central differences of Pinocchio's tau along the exact motion."""
    data = model.createData()

    def tau(s):
        return np.array([pin.rnea(model, data, *(motion(x, j)[0] for j in range(3)))
                         for x in s])

    lo, mid, hi = tau(t - h), tau(t), tau(t + h)
    return [(hi - lo) / (2 * h), (hi - 2 * mid + lo) / h**2]


def plot(t, t31, routes: dict, k: int, path: Path, unit: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ["\\tau", "\\dot\\tau", "\\ddot\\tau"]
    fig, axes = plt.subplots(4, 2, figsize=(11, 11), sharex=True)
    for j in range(7):
        ax = axes.flat[j]
        ax.plot(t, routes["PGA"][0][k][:, j], "-", lw=1.5, label="PGA")
        if k < 2:
            ax.plot(t, routes["Pinocchio"][0][k][:, j], "--", lw=1.0, label="Pinocchio")
        if k > 0:
            ax.plot(t, routes["finite differences"][0][k - 1][:, j], ":", lw=1.5,
                    label="finite differences")
        ax.plot(t31, routes["POE"][1][k][:, j], "o", ms=4, mfc="none", label="POE (31 samples)")
        ax.set_ylabel(f"${names[k]}_{j + 1}$ ({unit})")
        ax.grid(True, alpha=0.3)
    axes.flat[7].axis("off")
    axes.flat[0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    axes[2, 1].set_xlabel("t (s)")
    fig.suptitle(f"Panda on Müller's test motion: ${names[k]}$, all seven joints")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-gravity", action="store_true", help="as in Müller's script")
    parser.add_argument("--samples", type=int, default=501)
    parser.add_argument("--out", type=Path, default=Path("results/paper_validation"),
                        help="directory of the figures")
    args = parser.parse_args(argv)
    gravity = (0.0, 0.0, 0.0) if args.no_gravity else (0.0, 0.0, -9.81)
    robot = pc.RobotModel.from_example_robot_data("panda", gravity=gravity)
    model = robot.pinocchio_model
    t = np.linspace(0.0, DURATION, args.samples)
    t31 = np.linspace(0.0, DURATION, PAPER_SAMPLES)
    f_pga = pc.inverse_dynamics(robot, order=2)
    f_poe = poe_inverse_dynamics(model, order=2)
    routes = {
        "PGA": (casadi_route(f_pga, t), casadi_route(f_pga, t31)),
        "POE": (casadi_route(f_poe, t), casadi_route(f_poe, t31)),
        "Pinocchio": (pinocchio_route(model, t), None),
        "finite differences": (finite_difference_route(model, t), None),
    }
    pga = routes["PGA"][0]
    report = {}
    print(f"Panda, q = A cos(w t), t in [0, 5] s, {args.samples} samples, gravity {gravity}")
    print("largest |difference| to PGA (absolute; relative to max |PGA|):")
    for name, quantities in (("POE", routes["POE"][0]), ("Pinocchio", routes["Pinocchio"][0]),
                             ("finite differences", [None] + routes["finite differences"][0])):
        for k, label in enumerate(("tau", "tau'", "tau''")):
            if k >= len(quantities) or quantities[k] is None:
                continue
            err = float(np.max(np.abs(quantities[k] - pga[k])))
            rel = err / float(np.max(np.abs(pga[k])))
            report[f"{name}:{label}"] = err
            print(f"  {name:20s} {label:6s} {err:10.3e}  ({rel:.1e})")
    args.out.mkdir(parents=True, exist_ok=True)
    units = ["N m", "N m/s", "N m/s$^2$"]
    for k, stem in enumerate(("paper_tau", "paper_dtau", "paper_ddtau")):
        plot(t, t31, routes, k, args.out / f"{stem}.png", units[k])
    plot_errors(t, routes, args.out / "paper_errors.png")
    print(f"figures in {args.out}")
    return report


def plot_errors(t, routes: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pga = routes["PGA"][0]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharey=False)
    labels = ("tau", "tau'", "tau''")
    for k, ax in enumerate(axes):
        ax.semilogy(t, np.max(np.abs(routes["POE"][0][k] - pga[k]), axis=1) + 1e-18, label="POE")
        if k < 2:
            ax.semilogy(t, np.max(np.abs(routes["Pinocchio"][0][k] - pga[k]), axis=1) + 1e-18,
                        label="Pinocchio")
        if k > 0:
            fd = routes["finite differences"][0][k - 1]
            ax.semilogy(t, np.max(np.abs(fd - pga[k]), axis=1), label="finite differences")
        ax.set_title(f"max over joints |{labels[k]} - {labels[k]} (PGA)|")
        ax.set_xlabel("t (s)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
