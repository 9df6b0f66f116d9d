"""Müller's POE baseline against independent references: Pinocchio (tau, and tau' through
computeRNEADerivatives and the chain rule), CasADi AD of the independent RNEA, and the PGA
algorithm (a different formulation written separately)."""

import numpy as np
import pinocchio as pin
import pytest

import pga_casadi as pc
from pga_casadi.baselines.poe import ScrewChain, poe_inverse_dynamics
from pga_casadi.baselines.rnea import ad_inverse_dynamics
from pga_casadi.testing.chains import random_chain


@pytest.fixture(scope="module")
def panda():
    return pc.RobotModel.from_example_robot_data("panda")


def _inputs(n, count, seed):
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1.5, 1.5, n) for _ in range(count)]


def _eval(f, x):
    out = f(*x)
    out = out if isinstance(out, tuple) else (out,)
    return [np.array(v).ravel() for v in out]


def test_panda_order2_matches_pga(panda):
    f_poe = poe_inverse_dynamics(panda.pinocchio_model, order=2)
    f_pga = pc.inverse_dynamics(panda, order=2)
    for seed in range(3):
        x = _inputs(panda.n, 5, seed)
        for a, b in zip(_eval(f_poe, x), _eval(f_pga, x), strict=True):
            assert np.max(np.abs(a - b)) < 1e-9


def test_panda_tau_and_dtau_match_pinocchio(panda):
    model = panda.pinocchio_model
    data = model.createData()
    f = poe_inverse_dynamics(model, order=1)
    q, dq, ddq, d3q = _inputs(panda.n, 4, 7)
    tau, dtau = _eval(f, [q, dq, ddq, d3q])
    assert np.allclose(tau, pin.rnea(model, data, q, dq, ddq), atol=1e-10)
    dq_, dv_, da_ = pin.computeRNEADerivatives(model, data, q, dq, ddq)
    M = np.triu(da_) + np.triu(da_, 1).T
    assert np.allclose(dtau, dq_ @ dq + dv_ @ ddq + M @ d3q, atol=1e-9)


@pytest.mark.parametrize("source", ["pinocchio", "robot_model"])
def test_mixed_chain_order3_matches_ad_rnea(source):
    # revolute and prismatic joints with unaligned axes; both ways of reading the model
    model = random_chain(5, seed=3, prismatic_every=2)
    chain = model if source == "pinocchio" else pc.RobotModel.from_pinocchio(model)
    f_poe = poe_inverse_dynamics(chain, order=3)
    f_ad = ad_inverse_dynamics(model, order=3)
    x = _inputs(5, 6, 11)
    for a, b in zip(_eval(f_poe, x), _eval(f_ad, x), strict=True):
        assert np.max(np.abs(a - b)) < 1e-9 * max(1.0, np.max(np.abs(b)))


def test_order0_matches_rnea_with_custom_gravity():
    model = random_chain(4, seed=5, prismatic_every=3, gravity=(0.3, -1.0, -9.0))
    f = poe_inverse_dynamics(model, order=0)
    q, dq, ddq = _inputs(4, 3, 2)
    (tau,) = _eval(f, [q, dq, ddq])
    assert np.allclose(tau, pin.rnea(model, model.createData(), q, dq, ddq), atol=1e-10)


def test_poe_is_a_drop_in_for_pga(panda):
    """Same input and output names as pga_casadi.inverse_dynamics, and the same values at
    random states: the two formulations are independent, so each checks the other."""
    f = poe_inverse_dynamics(panda, order=2)
    g = pc.inverse_dynamics(panda, order=2)
    assert f.name_in() == g.name_in() and f.name_out() == g.name_out()
    x = _inputs(panda.n, 5, 9)
    for a, b in zip(_eval(f, x), _eval(g, x), strict=True):
        assert np.max(np.abs(a - b)) < 1e-9 * max(1.0, np.max(np.abs(b)))


def test_bad_arguments_raise(panda):
    with pytest.raises(ValueError, match="order"):
        poe_inverse_dynamics(panda, order=-1)
    with pytest.raises(ValueError, match="order"):
        poe_inverse_dynamics(panda, order=1.5)
    with pytest.raises(ValueError, match="model"):
        poe_inverse_dynamics("panda")


def test_screw_chain_from_robot_model_equals_from_pinocchio(panda):
    a = ScrewChain.from_pinocchio(panda.pinocchio_model)
    b = ScrewChain.from_robot_model(panda)
    for name in ("screws", "masses", "coms", "inertias", "gravity"):
        assert np.allclose(getattr(a, name), getattr(b, name), atol=1e-9), name
