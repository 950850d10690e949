"""The reference signals against their closed forms: values, first and second derivatives, shapes."""

from __future__ import annotations

import numpy as np
import pytest

from servosynth.verification.references import (
    PointToPoint,
    Ramp,
    Sinusoid,
    Step,
    Tabulated,
    Waypoints,
)

T = np.linspace(-0.5, 4.0, 91)


def _p7(tau):
    """The 7th-order rest-to-rest polynomial and its derivatives in tau, from its coefficients."""
    c = np.array([-20.0, 70.0, -84.0, 35.0, 0.0, 0.0, 0.0, 0.0])
    return [np.polyval(np.polyder(c, k), tau) for k in range(4)]


def _every(ref):
    """``derivatives`` at each time of ``T`` one by one, stacked."""
    return [np.array(x) for x in zip(*(ref.derivatives(t) for t in T), strict=True)]


def test_step_scalar_and_vector():
    s = Step(2.5, t0=1.0)
    assert s(0.99) == 0.0 and s(1.0) == 2.5 and isinstance(s(3.0), float)
    np.testing.assert_array_equal(s(T), np.where(T >= 1.0, 2.5, 0.0))
    assert s.derivatives(2.0) == (2.5, 0.0, 0.0)
    assert s.breakpoints == (1.0,) and s.affine(0.5) == (0.0, 0.0) and s.affine(1.5) == (2.5, 0.0)
    v = Step([1.0, -0.8], t0=0.5, offset=[0.2, 0.3])
    assert v.shape == (2,) and v.amplitude == (1.0, -0.8)
    r, rd, rdd = v.derivatives(0.7)
    np.testing.assert_allclose(r, [1.2, -0.5])
    np.testing.assert_array_equal(rd, [0.0, 0.0])
    np.testing.assert_array_equal(rdd, [0.0, 0.0])
    np.testing.assert_array_equal(v(0.2), [0.2, 0.3])
    assert v(T).shape == (T.size, 2)
    assert v == Step((1.0, -0.8), 0.5, (0.2, 0.3)) and hash(v) == hash(Step((1.0, -0.8), 0.5, (0.2, 0.3)))


def test_ramp_values_and_rates():
    r = Ramp(0.4, t0=1.0, offset=0.1)
    np.testing.assert_allclose(r(T), np.where(T >= 1.0, 0.1 + 0.4 * (T - 1.0), 0.1), rtol=0, atol=1e-15)
    v, rate, acc = r.derivatives(T)
    np.testing.assert_array_equal(rate, np.where(T >= 1.0, 0.4, 0.0))
    np.testing.assert_array_equal(acc, 0.0)
    assert r.affine(3.0) == pytest.approx((0.9, 0.4)) and r.affine(0.0) == (0.1, 0.0)
    assert Ramp(0.4)(2.0) == pytest.approx(0.8)
    vec = Ramp([1.0, -2.0], offset=[0.0, 1.0])
    np.testing.assert_allclose(vec(0.5), [0.5, 0.0])
    np.testing.assert_array_equal(vec.derivatives(0.5)[1], [1.0, -2.0])


def test_sinusoid_against_sin_and_cos():
    a, w, p, c = 0.3, 2.0, 0.4, 0.1
    r, rd, rdd = Sinusoid(a, w, p, c).derivatives(T)
    np.testing.assert_allclose(r, c + a * np.sin(w * T + p), rtol=0, atol=1e-15)
    np.testing.assert_allclose(rd, a * w * np.cos(w * T + p), rtol=0, atol=1e-15)
    np.testing.assert_allclose(rdd, -a * w * w * np.sin(w * T + p), rtol=0, atol=1e-15)
    assert Sinusoid(1.0, np.pi)(0.5) == pytest.approx(1.0)
    vec = Sinusoid([np.pi / 12, 0.1], 2 * np.pi, offset=[0.0, 0.3])  # scalar omega broadcasts
    assert vec.shape == (2,) and vec.omega_rad_s == 2 * np.pi
    np.testing.assert_allclose(vec(0.25), [np.pi / 12, 0.4])


@pytest.mark.parametrize(("q0", "q1"), [(0.2, 1.4), ([0.0, 1.0], [1.0, -0.6])])
def test_point_to_point_is_the_7th_order_polynomial(q0, q1):
    dur, t0 = 1.5, 0.5
    ref = PointToPoint(q0, q1, dur, t0)
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    d = q1 - q0
    tau = np.clip((T - t0) / dur, 0.0, 1.0)
    p, dp, ddp, _ = _p7(tau)
    inside = ((T > t0) & (T < t0 + dur))[:, None] if d.ndim else (T > t0) & (T < t0 + dur)
    if d.ndim:
        p, dp, ddp, tau = p[:, None], dp[:, None], ddp[:, None], tau[:, None]
    r, rd, rdd = ref.derivatives(T)
    np.testing.assert_allclose(r, q0 + d * p, rtol=0, atol=1e-13)
    np.testing.assert_allclose(rd, np.where(inside, d * dp / dur, 0.0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(rdd, np.where(inside, d * ddp / dur**2, 0.0), rtol=0, atol=1e-11)
    # boundary conditions: rest at both ends with zero acceleration and jerk
    for k in range(1, 4):
        assert _p7(np.array([0.0, 1.0]))[k] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert _p7(np.array([0.0, 1.0]))[0] == pytest.approx([0.0, 1.0])
    np.testing.assert_array_equal(ref(t0), q0)
    np.testing.assert_allclose(ref(t0 + dur), q1, rtol=0, atol=1e-15)
    for te, side in ((t0, 1.0), (t0 + dur, -1.0)):
        _, v_e, a_e = ref.derivatives(te)
        assert np.all(np.abs(v_e) == 0.0) and np.all(np.abs(a_e) == 0.0)
        # zero jerk: the acceleration leaves zero quadratically, 420 d h^2 / T^4 (sign from the side)
        for h in (1e-3, 1e-4):
            want = 420.0 * d * h**2 / dur**4 * (1.0 if side > 0 else -1.0)
            np.testing.assert_allclose(ref.derivatives(te + side * h)[2], want, rtol=2e-2)
    # half way at the middle, peak velocity 35/16 of the mean
    np.testing.assert_allclose(ref(t0 + dur / 2), (q0 + q1) / 2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ref.derivatives(t0 + dur / 2)[1], 35 / 16 * d / dur, rtol=1e-14)
    assert ref.breakpoints == (t0, t0 + dur)


def test_waypoints_dwell_and_end_points_and_consistent_derivatives():
    p = Waypoints([[0.0, 1.0], [1.0, -1.0], [1.0, -1.0], [0.5, 0.0]], [1.0, 0.5, 2.0])
    np.testing.assert_array_equal(p(0.0), [0, 1])
    np.testing.assert_array_equal(p(1.2), [1, -1])
    np.testing.assert_array_equal(p(9.0), [0.5, 0])
    assert p.breakpoints == (0.0, 1.0, 1.5, 3.5)
    for ref in (p, Sinusoid([np.pi / 12, 0.1], 2 * np.pi, offset=[0.0, 0.3])):
        for t in (0.3, 1.7, 2.9):
            h = 1e-6
            assert np.allclose((ref(t + h) - ref(t - h)) / (2 * h), ref.derivatives(t)[1], atol=1e-7)
            rd = [ref.derivatives(x)[1] for x in (t + h, t - h)]
            assert np.allclose((rd[0] - rd[1]) / (2 * h), ref.derivatives(t)[2], atol=1e-5)
    assert np.allclose(p.derivatives(0.999999)[1], 0.0, atol=1e-10)  # rest-to-rest: zero velocity


@pytest.mark.parametrize(
    "ref",
    [
        Step(1.5, 1.0),
        Step([1.0, -2.0], 2.0, [0.5, 0.5]),
        Ramp(0.3, 0.5),
        Ramp([0.3, -0.1], 0.5, [1.0, 0.0]),
        Sinusoid(0.2, 3.0, 0.1),
        Sinusoid([0.2, 0.5], [3.0, 1.0], 0.0, [0.0, 1.0]),
        PointToPoint(0.0, 1.0, 2.0, 0.5),
        Waypoints([0.0, 1.0, 1.0, -0.5], [1.0, 0.5, 1.5]),
        Waypoints([[0.0, 0.0], [1.0, 2.0], [0.0, 1.0]], [1.0, 2.0], 0.25),
        Tabulated([0.0, 1.0, 2.5], [0.0, 2.0, 1.0]),
        Tabulated([0.0, 1.0, 2.5, 3.0], [[0.0, 1.0], [2.0, 0.0], [1.0, 1.0], [0.0, 0.5]]),
        Tabulated([0.0, 1.0, 2.5, 3.0], [0.0, 2.0, 1.0, 0.5], "cubic"),
        Tabulated([0.0, 1.0, 2.5, 3.0], [[0.0, 1.0], [2.0, 0.0], [1.0, 1.0], [0.0, 0.5]], "cubic"),
    ],
)
def test_vectorised_evaluation_equals_the_pointwise_one(ref):
    every = _every(ref)
    for got, want in zip(ref.derivatives(T), every, strict=True):
        assert np.shape(got) == T.shape + ref.shape
        np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(ref(T), every[0], rtol=1e-15, atol=1e-15)
    if not ref.shape:
        assert isinstance(ref(0.3), float)
    if ref.traceable:  # the symbolic piece in floats is the numeric reference
        for t in (0.3, 1.2, 2.9):
            for got, want in zip(ref.symbolic(t, ref.constants(t)), ref.derivatives(t), strict=True):
                np.testing.assert_allclose(np.ravel(got), np.ravel(want), rtol=1e-14, atol=1e-14)


def test_tabulated_linear_and_cubic():
    lin = Tabulated((0.0, 1.0, 3.0), (0.0, 2.0, 1.0))
    assert lin(0.5) == 1.0 and lin(-1.0) == 0.0 and lin(5.0) == 1.0 and lin(2.0) == 1.5
    np.testing.assert_array_equal(
        lin.derivatives(np.array([-1.0, 0.0, 0.5, 1.0, 2.0, 3.0, 4.0]))[1], [0, 2, 2, -0.5, -0.5, 0, 0]
    )
    assert lin.breakpoints == (0.0, 1.0, 3.0)
    # not-a-knot: a cubic through four or more samples is reproduced with its derivatives
    ts = np.array([0.0, 0.4, 1.1, 1.5, 2.0])
    c = [0.5, -1.0, 0.3, 2.0]
    cub = Tabulated(ts, np.polyval(c, ts), "cubic")
    x = np.linspace(0.05, 1.95, 20)
    r, rd, rdd = cub.derivatives(x)
    np.testing.assert_allclose(r, np.polyval(c, x), rtol=1e-12)
    np.testing.assert_allclose(rd, np.polyval(np.polyder(c), x), rtol=1e-11)
    np.testing.assert_allclose(rdd, np.polyval(np.polyder(c, 2), x), rtol=1e-10, atol=1e-12)
    assert cub.derivatives(-1.0) == (2.0, 0.0, 0.0) and cub(3.0) == pytest.approx(np.polyval(c, 2.0))
    assert cub.breakpoints == (0.0, 2.0)
    with pytest.raises(ValueError):
        Tabulated((0.0, 0.0), (1.0, 2.0))
    with pytest.raises(ValueError):
        Tabulated((0.0, 1.0), (1.0, 2.0), "spline")


def test_invalid_references():
    with pytest.raises(ValueError):
        PointToPoint(0.0, 1.0, 0.0)
    with pytest.raises(ValueError):
        Waypoints([0.0, 1.0], [1.0, 2.0])
    with pytest.raises(ValueError):
        Step([[1.0, 2.0]])
