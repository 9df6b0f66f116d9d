"""PGA operations against independent computations: a generic 16-component geometric product
(tests/ga_reference.py), 4x4 homogeneous matrices, the 6x6 adjoint of screw theory, and
algebraic identities."""

import casadi as ca
import numpy as np
import pytest

from pga_casadi import algebra as A

import ga_reference as ga

rng = np.random.default_rng(42)


def num(x) -> np.ndarray:
    return np.array(ca.DM(x) if not isinstance(x, np.ndarray) else x, dtype=float).reshape(-1)


def random_motor() -> np.ndarray:
    """A normalised motor: the series exponential (generic GA) of a random bivector."""
    B = ga.line(rng.normal(size=6))
    out, term = np.zeros(16), np.zeros(16)
    out[0] = term[0] = 1.0
    for k in range(1, 40):
        term = ga.gp(term, B) / k
        out += term
    return ga.as_motor(out)


def ga_sandwich(M, X_ga):
    m = ga.motor(M)
    return ga.gp(ga.gp(ga.reverse(m), X_ga), m)


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def homogeneous(M) -> np.ndarray:
    """4x4 matrix of the motion X -> M~ X M, read off the generic product acting on points."""
    origin = ga.as_point(ga_sandwich(M, ga.point([0, 0, 0, 1])))[:3]
    cols = [ga.as_point(ga_sandwich(M, ga.point([*e, 1])))[:3] - origin for e in np.eye(3)]
    T = np.eye(4)
    T[:3, :3] = np.column_stack(cols)
    T[:3, 3] = origin
    return T


def adjoint(T) -> np.ndarray:
    """6x6 adjoint of screw theory for twists [w; v]: [[R, 0], [p^ R, R]]."""
    R, p = T[:3, :3], T[:3, 3]
    return np.block([[R, np.zeros((3, 3))], [skew(p) @ R, R]])


def test_motor_product_matches_generic_geometric_product():
    for _ in range(20):
        M1, M2 = rng.normal(size=8), rng.normal(size=8)  # any even elements, not only motors
        ref = ga.gp(ga.motor(M1), ga.motor(M2))
        assert ga.residual_outside(ref, ga.MOTOR_BASIS) == 0.0
        assert np.allclose(num(A.motor_product(M1, M2)), ga.as_motor(ref), atol=1e-14)


def test_reverse_matches_generic_reverse():
    M = rng.normal(size=8)
    assert np.allclose(num(A.reverse(M)), ga.as_motor(ga.reverse(ga.motor(M))))


def test_sandwich_matches_generic_product_and_screw_adjoint():
    for _ in range(20):
        M, L = random_motor(), rng.normal(size=6)
        ref = ga_sandwich(M, ga.line(L))
        assert ga.residual_outside(ref, ga.LINE_BASIS) < 1e-14
        out = num(A.sandwich(M, L))
        assert np.allclose(out, ga.as_line(ref), atol=1e-13)
        assert np.allclose(out, adjoint(homogeneous(M)) @ L, atol=1e-13)


def test_rotation_translation_and_point_sandwich_match_homogeneous_matrix():
    for _ in range(10):
        M = random_motor()
        T = homogeneous(M)
        R, t = A.motor_rotation_translation(M)
        assert np.allclose(np.array(R), T[:3, :3], atol=1e-13)
        assert np.allclose(num(t), T[:3, 3], atol=1e-13)
        P = np.r_[rng.normal(size=3), 1.0]
        assert np.allclose(num(A.sandwich_point(M, P)), T @ P, atol=1e-13)
        # and back: the motor of (R, t) is M up to its sign (eq. 30 remark)
        M_back = A.motor_from_rotation_translation(T[:3, :3], T[:3, 3])
        assert min(np.abs(M_back - M).max(), np.abs(M_back + M).max()) < 1e-12


def test_bracket_matches_commutator_and_twist_cross_product():
    for _ in range(20):
        X, V = rng.normal(size=6), rng.normal(size=6)
        ref = 0.5 * (ga.gp(ga.line(X), ga.line(V)) - ga.gp(ga.line(V), ga.line(X)))
        out = num(A.bracket(X, V))
        assert np.allclose(out, ga.as_line(ref), atol=1e-14)
        # screw theory: d/dt X = ad_V X, ad_V = [[w^, 0], [v^, w^]]
        w, v = V[:3], V[3:]
        ad = np.block([[skew(w), np.zeros((3, 3))], [skew(v), skew(w)]])
        assert np.allclose(out, ad @ X, atol=1e-14)


def test_bracket_is_the_velocity_of_a_moved_line():
    """d/dt (M~ L M) = [M~ L M, V] with V = 2 M~ M' (eq. 46, 47), by finite differences."""
    B, Bdot = rng.normal(size=6), rng.normal(size=6)
    L = rng.normal(size=6)
    M = lambda t: num(A.exp_bivector(B + t * Bdot))  # noqa: E731
    h = 1e-6
    Mdot = (M(h) - M(-h)) / (2 * h)
    V = 2 * num(A.motor_product(A.reverse(M(0)), Mdot))
    assert np.abs(V[[0, 7]]).max() < 1e-8  # a twist is a pure bivector
    X = lambda t: num(A.sandwich(M(t), L))  # noqa: E731
    Xdot = (X(h) - X(-h)) / (2 * h)
    assert np.allclose(Xdot, num(A.bracket(X(0), V[1:7])), atol=1e-7)


def test_jacobi_identity():
    X, Y, Z = rng.normal(size=(3, 6))
    b = A.bracket
    total = b(X, b(Y, Z)) + b(Y, b(Z, X)) + b(Z, b(X, Y))
    assert np.abs(num(total)).max() < 1e-13


def series_exp(B) -> np.ndarray:
    out, term = np.zeros(16), np.zeros(16)
    out[0] = term[0] = 1.0
    for k in range(1, 60):
        term = ga.gp(term, ga.line(B)) / k
        out += term
    return ga.as_motor(out)


@pytest.mark.parametrize("scale", [2.0, 0.7, 0.3, 1e-3, 1e-9, 0.0])
def test_exp_bivector_matches_series_at_every_scale(scale):
    for _ in range(5):
        B = scale * rng.normal(size=6)
        assert np.allclose(num(A.exp_bivector(B)), series_exp(B), atol=1e-14, rtol=1e-13)


def test_exp_bivector_derivatives_are_right_through_zero():
    """The Taylor-safe form has the right derivatives at theta = 0 (no hidden branch)."""
    s = ca.SX.sym("s")
    B0, dB = np.zeros(6), rng.normal(size=6)
    dB[3:] = rng.normal(size=3)
    E = A.exp_bivector(ca.DM(B0) + s * ca.DM(dB))
    d1 = ca.Function("d1", [s], [ca.jacobian(E, s)])
    d2 = ca.Function("d2", [s], [ca.jacobian(ca.jacobian(E, s), s)])
    h = 1e-4
    for s0 in (0.0, 0.5):  # 0.5 * |dB| crosses the series bound
        fd1 = (series_exp(B0 + (s0 + h) * dB) - series_exp(B0 + (s0 - h) * dB)) / (2 * h)
        fd2 = (series_exp(B0 + (s0 + h) * dB) - 2 * series_exp(B0 + s0 * dB)
               + series_exp(B0 + (s0 - h) * dB)) / h**2
        assert np.allclose(num(d1(s0)), fd1, atol=1e-7)
        assert np.allclose(num(d2(s0)), fd2, atol=1e-5)


def test_joint_motors_are_exponentials_and_normalised():
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    L = A.line_from_point_direction(rng.normal(size=3), d)
    Linf = np.r_[0, 0, 0, d]
    for q in (0.0, 0.3, -2.5):
        Mr = num(A.joint_motor(q, L))
        Mp = num(A.joint_motor(q, Linf, prismatic=True))
        assert np.allclose(Mr, series_exp(q / 2 * L), atol=1e-14)
        assert np.allclose(Mp, series_exp(q / 2 * Linf), atol=1e-14)
        for M in (Mr, Mp):  # M~ M = 1 (eq. 28)
            assert np.allclose(num(A.motor_product(A.reverse(M), M)), [1, 0, 0, 0, 0, 0, 0, 0], atol=1e-14)
        # exp(l) exp(-l) = 1
        assert np.allclose(num(A.motor_product(Mr, A.joint_motor(-q, L))), np.eye(8)[0], atol=1e-14)
    # revolute: +q about the line (right hand rule) moves a point p to R(q) (p - r) + r
    r, q = np.cross(L[:3], L[3:]), 0.4
    T = homogeneous(num(A.joint_motor(q, L)))
    K = skew(L[:3])
    R = np.eye(3) + np.sin(q) * K + (1 - np.cos(q)) * K @ K
    assert np.allclose(T[:3, :3], R, atol=1e-14)
    assert np.allclose(T[:3, 3], r - R @ r, atol=1e-14)
    # prismatic: translation by q along u
    T = homogeneous(num(A.joint_motor(q, Linf, prismatic=True)))
    assert np.allclose(T[:3, 3], q * d, atol=1e-14)


def test_pairing_is_the_pseudoscalar_of_the_wedge():
    for _ in range(10):
        L, w = rng.normal(size=(2, 6))
        wedge = ga.outer(ga.line(w), ga.line(L))
        s, mask = ga.MOTOR_BASIS[7]
        assert np.isclose(float(num(A.pairing(L, w))[0]), s * wedge[mask], atol=1e-14)


def test_poincare_dual_pairs_each_basis_line_with_its_complement():
    s, mask = ga.MOTOR_BASIS[7]
    for e in np.eye(6):
        wedge = ga.outer(ga.line(e), ga.line(num(A.dual_line(e))))
        assert s * wedge[mask] == pytest.approx(1.0)


def test_meets_match_outer_products():
    p1, p2, p3 = rng.normal(size=(3, 4))
    L = rng.normal(size=6)
    assert np.allclose(num(A.meet_planes(p1, p2)), ga.as_line(ga.outer(ga.plane(p1), ga.plane(p2))))
    assert np.allclose(num(A.meet_line_plane(L, p3)), ga.as_point(ga.outer(ga.line(L), ga.plane(p3))))
    ref = ga.outer(ga.outer(ga.plane(p1), ga.plane(p2)), ga.plane(p3))
    assert np.allclose(num(A.meet_planes3(p1, p2, p3)), ga.as_point(ref))


def test_paper_example_meet_of_two_planes():
    """Sect. 2.2: (e1 - e0) ^ e2 = e12 - e02, the z-parallel line through (1, 0, 0)."""
    L = num(A.meet_planes([1, 0, 0, -1], [0, 1, 0, 0]))
    assert np.allclose(L, [0, 0, 1, 0, -1, 0])


def test_joins_are_the_lines_and_planes_through_points():
    P1, P2, P3 = (np.r_[rng.normal(size=3), 1.0] for _ in range(3))
    L = num(A.join_points(P1, P2))
    assert np.allclose(L[:3], P2[:3] - P1[:3])  # direction P1 -> P2
    assert np.allclose(L[3:], np.cross(P1[:3], P2[:3]))  # moment r x d
    plane = num(A.join_points3(P1, P2, P3))
    for P in (P1, P2, P3):
        assert abs(plane[:3] @ P[:3] + plane[3]) < 1e-12  # each point lies on the plane
    # the join is the Poincare dual of the meet of the duals: J(J(a) ^ J(b))
    ref = ga.outer(ga.plane(P1), ga.plane(P2))  # J keeps point/plane coordinates
    assert np.allclose(L, num(A.dual_line(ga.as_line(ref))))


def test_operations_accept_sx_mx_dm_and_numpy():
    """Each operation gives the numbers of the reference algebra (tests/ga_reference.py)
    whatever the argument type: numpy, DM, and SX or MX symbols evaluated by a Function."""
    M1, M2, L, X = random_motor(), random_motor(), rng.normal(size=6), rng.normal(size=6)
    gl, gx = ga.line(L), ga.line(X)
    ref = [ga.as_line(ga_sandwich(M1, gl)), ga.as_line((ga.gp(gl, gx) - ga.gp(gx, gl)) / 2),
           ga.as_motor(ga.gp(ga.motor(M1), ga.motor(M2)))]
    assert np.allclose(num(A.sandwich(M1, L)), ref[0], atol=1e-12)
    assert np.allclose(num(A.bracket(L, X)), ref[1], atol=1e-12)
    assert np.allclose(num(A.motor_product(M1, M2)), ref[2], atol=1e-12)
    for kind in (ca.SX, ca.MX):
        m1, m2, l, x = kind.sym("m1", 8), kind.sym("m2", 8), kind.sym("l", 6), kind.sym("x", 6)
        f = ca.Function("f", [m1, m2, l, x], [A.sandwich(m1, l), A.bracket(l, x), A.motor_product(m1, m2)])
        for got, want in zip(f(M1, M2, L, X), ref, strict=True):
            assert np.allclose(num(got), want, atol=1e-12), kind
    dm = A.sandwich(ca.DM(M1), ca.DM(L))
    assert isinstance(dm, ca.DM) and np.allclose(num(dm), ref[0], atol=1e-12)


def test_wrong_sizes_are_named():
    with pytest.raises(ValueError, match="line must have 6 entries"):
        A.sandwich(np.eye(8)[0], np.zeros(5))
    with pytest.raises(ValueError, match="first motor must have 8 entries"):
        A.motor_product(np.zeros(7), np.zeros(8))
    with pytest.raises(ValueError, match="direction of a line must not be zero"):
        A.line_from_point_direction([0, 0, 0], [0, 0, 0])
