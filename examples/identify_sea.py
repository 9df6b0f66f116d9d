"""Identification of the elastic Panda: base inertial parameters and the SEA constants K, B, D.

    python examples/identify_sea.py [--periods 4] [--out results/identify_sea]

1. *Excitation*: a finite Fourier series per joint (Swevers et al. 1997), 5 harmonics of
   0.2 Hz (period 5 s), random coefficients (seeded) scaled into the Panda's position,
   velocity and acceleration limits; the motor torque and spring deflection along it are checked
   against Franka's torque limits and the 0.05 rad deflection limit.
2. *Experiment* (simulated): the independent plant ``ocp.ElasticJointPlant`` (Pinocchio's ABA
   on the link side) carries a known payload (1.5 kg point mass at (0.03, 0, 0.157) m in joint
   7's frame, ``pga_casadi.Payload``) and true SEA constants K (the Panda's stiff drives), B (Franka's
   rotor inertias) and D (motor damping 0.8 / 0.3 Nm s/rad). It is driven by a motor-position PD
   loop around the flat-map torque of the *nominal* model (no payload): ``u = u_ff + B wc^2
   (theta_ref - theta) + 2 zeta wc B (theta_ref' - theta')``, wc = 40 rad/s, zeta = 0.7.
   Measured at 1 kHz: q and theta with encoder noise (white, sigma = 1e-5 rad, about the
   resolution of a 19-bit encoder) and u with current-sensor noise (sigma = 0.05 Nm).
3. *Filter* (what the least squares see; not the simulator's states): every measured signal
   goes through the same zero-phase low-pass, a 4th-order Butterworth at 10 Hz applied forward
   and backward (``scipy.signal.sosfiltfilt``); first and second derivatives are central
   differences of the filtered signals; 0.5 s at each end (the filter's transient) is dropped,
   and the rest decimated by 10 (100 Hz).
4. *Least squares* on the two linear relations of the elastic joint:
   motor side, per joint, ``u = B theta'' + D theta' + K (theta - q)`` for (B, D, K);
   link side, ``K^ (theta - q) = Y_1(q, q', q'') beta`` for the base parameters beta
   (``pc.base_parameters``, ``pc.regressor``) with the K just identified. Standard errors
   are the least-squares ones times sqrt(5): the filtered noise is correlated over
   1 / (2 * 10 Hz) = 50 ms, five decimated samples.
5. *Validation* on another excitation (other seed, one period): the identified model predicts
   the motor torque, ``u^ = B^ theta'' + D^ theta' + Y_1 beta^``, from the filtered
   measurements, and (model error alone) from the simulator's exact states.

Writes identification.json and identification.md (the tables) under --out, and prints them.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import scipy.signal
from scipy.interpolate import CubicSpline

import ocp
import pga_casadi as pc
from ocp import panda
from pga_casadi import parameters as P
from pga_casadi.base_parameters import BaseParameters

PERIOD, HARMONICS = 5.0, 5
RATE = 1000.0  # samples per second
SIGMA_ENCODER, SIGMA_TORQUE = 1e-5, 0.05  # rad, Nm
CUTOFF, DECIMATE, EDGE = 10.0, 10, 0.5  # Hz, samples, s
WC, ZETA = 40.0, 0.7
DAMPING = np.array([0.8, 0.8, 0.8, 0.8, 0.3, 0.3, 0.3])  # true motor damping D [Nm s/rad]
PAYLOAD_MASS, PAYLOAD_OFFSET = 1.5, (0.03, 0.0, 0.157)  # kg, m in joint 7's frame
MARGIN = 0.8  # fraction of each kinematic limit the excitation may use


class Excitation:
    """``q(t) = q_0 + sum_l a_l sin(l w t) + b_l cos(l w t)`` per joint, w = 2 pi / PERIOD."""

    def __init__(self, seed: int):
        rng = np.random.default_rng(seed)
        n, L = 7, HARMONICS
        self.w = 2 * np.pi / PERIOD
        self.q0 = 0.5 * (panda.Q_MIN + panda.Q_MAX)
        a, b = rng.normal(size=(2, L, n)) / np.arange(1, L + 1)[:, None]
        self.a, self.b = a, b
        t = np.linspace(0.0, PERIOD, 2001)
        scale = np.inf * np.ones(n)
        half_range = 0.5 * (panda.Q_MAX - panda.Q_MIN) - 0.1
        for k, limit in enumerate((half_range, panda.DQ_MAX, panda.DDQ_MAX)):
            peak = np.abs(self._series(t, k, 1.0)).max(axis=0)
            scale = np.minimum(scale, MARGIN * limit / peak)
        self.a, self.b = a * scale, b * scale

    def _series(self, t, k, _unit):
        t = np.asarray(t, dtype=float)[:, None, None]
        lw = self.w * np.arange(1, HARMONICS + 1)[None, :, None]
        # k-th derivative of sin and cos: sin(x + k pi/2), cos(x + k pi/2)
        phase = lw * t + k * np.pi / 2
        return (lw**k * (self.a * np.sin(phase) + self.b * np.cos(phase))).sum(axis=1)

    def derivatives(self, t, count: int = 5) -> list:
        """``[q, q', ..., q^(count-1)]`` at times t, each (len(t), 7)."""
        out = [self._series(t, k, 1.0) for k in range(count)]
        out[0] = out[0] + self.q0
        return out


def flat(sea, robot, q_derivs) -> dict:
    """Flat maps (``ocp.sea.flat_maps``) at the rows of ``q_derivs``: theta, dtheta, u, tau."""
    f = ocp.sea.flat_maps(robot, sea)
    count = q_derivs[0].shape[0]
    out = f.map(count).call([x.T for x in q_derivs])
    return {name: np.array(v).T for name, v in zip(f.name_out(), out)}


def experiment(exc: Excitation, duration: float, plant, nominal_robot, sea, seed: int) -> dict:
    """Simulate the plant along the excitation under the PD loop; return the exact states and
    the noisy measurements at RATE."""
    n = 7
    t = np.arange(0.0, duration + 0.5 / RATE, 1.0 / RATE)
    ref = flat(sea, nominal_robot, exc.derivatives(t))
    reference = CubicSpline(t, np.hstack([ref["u"], ref["theta"], ref["dtheta"]]))
    B = sea.motor_inertia
    Kp, Kd = B * WC**2, 2 * ZETA * WC * B

    def control(tk, x):
        r = reference(tk)
        u_ff, th, dth = r[..., :n], r[..., n:2 * n], r[..., 2 * n:]
        return u_ff + Kp * (th - x[..., 2 * n:3 * n]) + Kd * (dth - x[..., 3 * n:])

    # start on the excitation with the true model's motor state (the robot is already moving)
    true_start = flat(sea, plant_robot(nominal_robot, plant), [d[:1] for d in exc.derivatives([0.0])])
    q0, dq0 = exc.derivatives([0.0], 2)
    x0 = np.concatenate([q0[0], dq0[0], true_start["theta"][0], true_start["dtheta"][0]])
    run = plant.simulate(control, x0, t[-1], t_eval=t, method="DOP853", rtol=1e-10, atol=1e-10,
                         feedback=True)
    X, u = run.x, run.u
    rng = np.random.default_rng(seed)
    ddq = np.array([plant.rhs(x, uk)[n:2 * n] for x, uk in zip(X, u)])  # exact, for validation only
    return {
        "t": t, "q": X[:, :n], "dq": X[:, n:2 * n], "ddq": ddq, "theta": X[:, 2 * n:3 * n],
        "dtheta": X[:, 3 * n:], "u": u,
        "ddtheta": (u - sea.motor_damping * X[:, 3 * n:] - sea.stiffness * (X[:, 2 * n:3 * n] - X[:, :n]))
        / B,
        "q_meas": X[:, :n] + rng.normal(0.0, SIGMA_ENCODER, (t.size, n)),
        "theta_meas": X[:, 2 * n:3 * n] + rng.normal(0.0, SIGMA_ENCODER, (t.size, n)),
        "u_meas": u + rng.normal(0.0, SIGMA_TORQUE, (t.size, n)),
        "tracking": float(np.abs(X[:, :n] - exc.derivatives(t, 1)[0]).max()),
        "u_peak": np.abs(u).max(axis=0), "deflection_peak": float(np.abs(X[:, 2 * n:3 * n] - X[:, :n]).max()),
    }


def plant_robot(nominal: pc.RobotModel, plant) -> pc.RobotModel:
    """The RobotModel of the plant's Pinocchio model (the true robot, payload included)."""
    return pc.RobotModel.from_pinocchio(plant.model, name="panda_payload")


def filtered(data: dict) -> dict:
    """The documented filter (module docstring, step 3): zero-phase Butterworth, central
    differences, edges dropped, decimation."""
    sos = scipy.signal.butter(4, CUTOFF, fs=RATE, output="sos")
    dt = 1.0 / RATE

    def low(x):
        return scipy.signal.sosfiltfilt(sos, x, axis=0)

    q, theta, u = low(data["q_meas"]), low(data["theta_meas"]), low(data["u_meas"])
    dq, dtheta = np.gradient(q, dt, axis=0), np.gradient(theta, dt, axis=0)
    ddq, ddtheta = np.gradient(dq, dt, axis=0), np.gradient(dtheta, dt, axis=0)
    edge = int(EDGE * RATE)
    keep = slice(edge, data["t"].size - edge, DECIMATE)
    return {k: v[keep] for k, v in dict(t=data["t"], q=q, dq=dq, ddq=ddq, theta=theta, dtheta=dtheta,
                                        ddtheta=ddtheta, u=u).items()}


def base_regressor(robot, base: BaseParameters, q, dq, ddq) -> np.ndarray:
    """``Y_1`` at each row, stacked: (7 rows) x b."""
    f = pc.regressor(robot, order=0)
    count = q.shape[0]
    Y = np.array(f.map(count).call([q.T, dq.T, ddq.T])[0])
    p = Y.shape[1] // count
    return np.vstack([base.columns(Y[:, k * p : (k + 1) * p]) for k in range(count)])


# The filtered noise is correlated over about 1 / (2 CUTOFF) s: of the decimated samples, one in
# CORRELATED is independent, so the least-squares standard errors (which assume independent
# residuals) are scaled by sqrt(CORRELATED).
CORRELATED = RATE / (2 * CUTOFF * DECIMATE)


def identify(robot, base: BaseParameters, m: dict) -> dict:
    """Step 4: per-joint LS for (B, D, K), then LS for beta with K^; standard errors from the
    residual variance, corrected for the filter's correlation (``CORRELATED``)."""
    n = 7
    B, D, K, sd_motor = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, 3))
    deflection = m["theta"] - m["q"]
    for i in range(n):
        A = np.column_stack([m["ddtheta"][:, i], m["dtheta"][:, i], deflection[:, i]])
        x, *_ = np.linalg.lstsq(A, m["u"][:, i], rcond=None)
        r = m["u"][:, i] - A @ x
        cov = CORRELATED * r @ r / (A.shape[0] - 3) * np.linalg.inv(A.T @ A)
        B[i], D[i], K[i] = x
        sd_motor[i] = np.sqrt(np.diag(cov))
    A = base_regressor(robot, base, m["q"], m["dq"], m["ddq"])
    b = (K * deflection).reshape(-1)
    beta, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = b - A @ beta
    cov = CORRELATED * r @ r / (A.shape[0] - A.shape[1]) * np.linalg.inv(A.T @ A)
    return {"B": B, "D": D, "K": K, "sd_B": sd_motor[:, 0], "sd_D": sd_motor[:, 1],
            "sd_K": sd_motor[:, 2], "beta": beta, "sd_beta": np.sqrt(np.diag(cov)),
            "condition": float(np.linalg.cond(A / np.linalg.norm(A, axis=0))),
            "rms_link_residual": float(np.sqrt(np.mean(r**2)))}


def predict_u(robot, base, est, q, dq, ddq, dtheta, ddtheta) -> np.ndarray:
    tau = (base_regressor(robot, base, q, dq, ddq) @ est["beta"]).reshape(-1, 7)
    return est["B"] * ddtheta + est["D"] * dtheta + tau


def run(periods: int = 4, validation_periods: int = 1, seed: int = 1) -> dict:
    robot = panda.panda_robot()
    sea_true = ocp.SEAParameters(7, stiffness=panda.K_STIFF, motor_inertia=panda.MOTOR_INERTIA,
                                 motor_damping=DAMPING)
    loaded = pc.Payload(PAYLOAD_MASS, PAYLOAD_OFFSET).attach(robot)  # in joint 7's frame
    plant = ocp.ElasticJointPlant(robot, sea_true, pinocchio_model=loaded.pinocchio_model)
    base = pc.base_parameters(robot)
    beta_true = base.of(P.model_parameters(loaded))

    start = time.perf_counter()
    exc = Excitation(seed)
    data = experiment(exc, periods * PERIOD, plant, robot, sea_true, seed=100 + seed)
    est = identify(robot, base, filtered(data))
    seconds = time.perf_counter() - start

    val_exc = Excitation(seed + 1000)
    val = experiment(val_exc, validation_periods * PERIOD, plant, robot, sea_true, seed=200 + seed)
    vm = filtered(val)
    u_hat = predict_u(robot, base, est, vm["q"], vm["dq"], vm["ddq"], vm["dtheta"], vm["ddtheta"])
    exact = predict_u(robot, base, est, val["q"], val["dq"], val["ddq"], val["dtheta"], val["ddtheta"])
    rms_u = np.sqrt(np.mean(val["u"] ** 2, axis=0))
    return {
        "robot": robot, "base": base, "beta_true": beta_true, "est": est, "sea": sea_true,
        "seconds": seconds, "samples": int(filtered(data)["t"].size),
        "experiment": {k: data[k] for k in ("tracking", "u_peak", "deflection_peak")},
        "validation": {
            "rms_u": rms_u,
            "rms_error_filtered": np.sqrt(np.mean((u_hat - vm["u"]) ** 2, axis=0)),
            "rms_error_exact": np.sqrt(np.mean((exact - val["u"]) ** 2, axis=0)),
            # rms of the torque noise after the ideal low-pass of the filter: sigma sqrt(2 fc / fs)
            "noise_floor": SIGMA_TORQUE * np.sqrt(2 * CUTOFF / RATE),
        },
    }


def tables(res: dict) -> str:
    est, sea = res["est"], res["sea"]
    rows = ["| joint | K true | K identified | err % | B true | B identified | err % | D true |"
            " D identified | err % |", "|---|" + "---|" * 9]
    for i in range(7):
        cells = [f"{i + 1}"]
        for key, true in (("K", sea.stiffness), ("B", sea.motor_inertia), ("D", sea.motor_damping)):
            cells += [f"{true[i]:.4g}", f"{est[key][i]:.6g}", f"{100 * (est[key][i] / true[i] - 1):+.3f}"]
        rows.append("| " + " | ".join(cells) + " |")
    names = res["base"].describe(P.parameter_names(res["robot"]))
    rows += ["", "| # | base parameter | true | identified | sd | err / sd |", "|---|---|---|---|---|---|"]
    for k, (true, got, sd) in enumerate(zip(res["beta_true"], est["beta"], est["sd_beta"])):
        z = (got - true) / sd
        rows.append(f"| {k + 1} | `{names[k]}` | {true:.6g} | {got:.6g} | {sd:.2g} | {z:+.2f} |")
    v = res["validation"]
    rows += ["", f"Validation (noise floor of the filtered torque: {v['noise_floor']:.4f} Nm):", "",
             "| joint | rms u [Nm] | rms error, filtered measurements [Nm] | rms error, exact states [Nm] |",
             "|---|---|---|---|"]
    for i in range(7):
        rows.append(f"| {i + 1} | {v['rms_u'][i]:.3f} | {v['rms_error_filtered'][i]:.4f} | "
                    f"{v['rms_error_exact'][i]:.5f} |")
    return "\n".join(rows)


def as_json(res: dict) -> dict:
    def plain(x):
        if isinstance(x, dict):
            return {k: plain(v) for k, v in x.items()}
        return x.tolist() if isinstance(x, np.ndarray) else x

    return plain({"est": res["est"], "beta_true": res["beta_true"], "seconds": res["seconds"],
                  "samples": res["samples"], "experiment": res["experiment"],
                  "validation": res["validation"], "base_names": res["base"].names,
                  "K_true": res["sea"].stiffness, "B_true": res["sea"].motor_inertia,
                  "D_true": res["sea"].motor_damping})


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--periods", type=int, default=4, help="excitation periods of 5 s")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default="results/identify_sea")
    args = parser.parse_args(argv)
    res = run(args.periods, seed=args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = tables(res)
    (out / "identification.md").write_text(text + "\n")
    (out / "identification.json").write_text(json.dumps(as_json(res), indent=1))
    e = res["experiment"]
    print(f"excitation: {args.periods} x {PERIOD} s, tracking error {e['tracking']:.2e} rad, "
          f"peak |u| {np.round(e['u_peak'], 1).tolist()} Nm, peak deflection {e['deflection_peak']:.4f} rad")
    print(f"{res['samples']} samples after filtering; simulation + identification {res['seconds']:.1f} s; "
          f"scaled regressor condition number {res['est']['condition']:.3g}")
    print(text)
    return res


if __name__ == "__main__":
    main()
