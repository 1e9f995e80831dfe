"""Reference trajectories: exact derivatives, boundary conditions, the factory and its errors."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

from flexjoint.model import reference as reference_module
from flexjoint.control.base import RefSample
from flexjoint.util.errors import InputError
from flexjoint.model.reference import Cubic, Fourier, Quintic, Septic, Sinusoid, make_reference, paper_reference

Q0 = np.array([0.0, -0.3, 1.2])
Q1 = np.array([1.5, 0.4, -0.8])
T = 2.5

REFERENCES = {
    "cubic": Cubic(Q0, Q1, T),
    "quintic": Quintic(Q0, Q1, T),
    "septic": Septic(Q0, Q1, T),
    "sine": Sinusoid([0.1, -0.2, 0.3], [0.5, 1.0, 0.25], 0.7, [0.0, 1.0, -2.0]),
    "fourier": Fourier([0.1, -0.2, 0.3], [[0.3, -0.1, 0.05], [0.0, 0.2, 0.0], [0.1, 0.1, -0.1]],
                       [[0.0, 0.05, 0.02], [0.1, -0.05, 0.01], [-0.2, 0.0, 0.03]], 2.2),
}


def _legacy_cubic(q0, q1, big_t, t, order):
    """The Cubic.derivatives code as it was before the rest-to-rest base class (orders 0..4)."""
    s = min(max(t, 0.0), big_t) / big_t
    inside = 0.0 <= t <= big_t
    delta = q1 - q0
    poly = [3 * s**2 - 2 * s**3, (6 * s - 6 * s**2) / big_t, (6 - 12 * s) / big_t**2, -12 / big_t**3, 0.0]
    out = np.empty((order + 1, q0.size))
    for k in range(order + 1):
        c = poly[k] if (k == 0 or inside) else 0.0
        out[k] = (q0 if k == 0 else 0.0) + delta * c
    return out


# --- derivatives against finite differences ---------------------------------------------------

@pytest.mark.parametrize("name", list(REFERENCES))
@pytest.mark.parametrize("t", [0.3, 1.1, 1.9, 2.2])
def test_derivatives_match_central_differences(name, t):
    ref = REFERENCES[name]
    h = 1e-4
    d = ref.derivatives(t, 4)
    lo, hi = ref.derivatives(t - h, 4), ref.derivatives(t + h, 4)
    for k in range(1, 5):
        fd = (hi[k - 1] - lo[k - 1]) / (2 * h)
        scale = max(1.0, np.max(np.abs(d[k])))
        # Central differences err by h^2/6 times the next-but-one derivative, plus eps/h round-off.
        np.testing.assert_allclose(fd, d[k], rtol=0, atol=1e-6 * scale, err_msg=f"{name} order {k}")


@pytest.mark.parametrize("name", ["cubic", "quintic", "septic"])
@pytest.mark.parametrize("t", [-3.0, -0.5, T + 0.5, T + 40.0])
def test_rest_to_rest_is_still_outside(name, t):
    ref = REFERENCES[name]
    d = ref.derivatives(t, 4)
    np.testing.assert_array_equal(d[0], Q0 if t < 0 else ref.derivatives(T, 0)[0])
    np.testing.assert_array_equal(d[1:], 0.0)


# --- boundary conditions -----------------------------------------------------------------------

@pytest.mark.parametrize("name, smooth", [("quintic", 2), ("septic", 3)])
def test_derivatives_vanish_at_both_ends_up_to_the_profile_order(name, smooth):
    """Quintic: velocity and acceleration vanish at the ends, the jerk jumps. Septic: velocity,
    acceleration and jerk vanish, the snap jumps."""
    ref = REFERENCES[name]
    for t in (0.0, T):
        d = ref.derivatives(t, 4)
        np.testing.assert_allclose(d[1:smooth + 1], 0.0, atol=1e-12)
        assert np.all(np.abs(d[smooth + 1]) > 1e-3)  # the next derivative does not vanish: it jumps
    np.testing.assert_allclose(ref(0.0).q, Q0, atol=1e-15)
    np.testing.assert_allclose(ref(T).q, Q1, atol=1e-15)


@pytest.mark.parametrize("name", ["cubic", "quintic", "septic"])
def test_position_is_continuous_through_the_end_and_held_after(name):
    ref = REFERENCES[name]
    at_end = ref(T).q
    np.testing.assert_allclose(at_end, Q1, atol=1e-15)
    for eps in (1e-9, 1e-6):
        np.testing.assert_allclose(ref(T - eps).q, at_end, atol=1e-8)
        np.testing.assert_array_equal(ref(T + eps).q, at_end)
    np.testing.assert_array_equal(ref(T + 1e6).q, at_end)
    np.testing.assert_allclose(ref(1e-9).q, Q0, atol=1e-8)
    np.testing.assert_array_equal(ref(-1e-9).q, Q0)


# --- the cubic is unchanged ---------------------------------------------------------------------

@pytest.mark.parametrize("t", [0.0, 3.0, 10.0, 17.3, 20.0, 25.0])
def test_paper_reference_is_eq_63(t):
    ref = paper_reference()
    tc = min(t, 20.0)
    q = 3 * np.pi / 800 * tc**2 - np.pi / 8000 * tc**3
    dq = 6 * np.pi / 800 * tc - 3 * np.pi / 8000 * tc**2 if t <= 20.0 else 0.0
    ddq = 6 * np.pi / 800 - 6 * np.pi / 8000 * tc if t <= 20.0 else 0.0
    sample = ref(t)
    np.testing.assert_allclose(sample.q, np.full(3, q), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(sample.dq, np.full(3, dq), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(sample.ddq, np.full(3, ddq), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("t", [-1.0, 0.0, 1e-3, 0.77, 1.3, 2.4999, T, T + 1.0])
def test_cubic_gives_bit_identical_numbers_to_the_old_code(t):
    ref = REFERENCES["cubic"]
    for order in range(5):
        np.testing.assert_array_equal(ref.derivatives(t, order), _legacy_cubic(Q0, Q1, T, t, order))
    paper = paper_reference()
    for tp in (t, 8 * t):
        np.testing.assert_array_equal(paper.derivatives(tp, 4), _legacy_cubic(np.zeros(3), np.full(3, np.pi / 2), 20.0, tp, 4))


def test_cubic_third_derivative_jumps_and_fourth_is_zero():
    ref = REFERENCES["cubic"]
    jerk = -12 * (Q1 - Q0) / T**3
    for t in (0.0, 0.4, 1.25, 2.1, T):
        np.testing.assert_allclose(ref(t).d3q, jerk, rtol=1e-15)
    for t in (-1e-9, T + 1e-9):
        np.testing.assert_array_equal(ref(t).d3q, 0.0)
    for t in (-1.0, 0.0, 1.0, T, T + 1.0):
        np.testing.assert_array_equal(ref(t).d4q, 0.0)
    # and its acceleration jumps too
    np.testing.assert_allclose(ref(0.0).ddq, 6 * (Q1 - Q0) / T**2, rtol=1e-15)
    np.testing.assert_array_equal(ref(-1e-9).ddq, 0.0)


# --- the sine --------------------------------------------------------------------------------------

@pytest.mark.parametrize("t", [0.0, 0.37, 2.0, -1.5])
def test_sine_derivatives_closed_form(t):
    offset, amp, f, phase = np.array([0.1, -0.2]), np.array([0.5, 2.0]), 1.3, np.array([0.4, -1.0])
    ref = Sinusoid(offset, amp, f, phase)
    w = 2 * np.pi * f
    x = w * t + phase
    expected = [offset + amp * np.sin(x), amp * w * np.cos(x), -amp * w**2 * np.sin(x),
                -amp * w**3 * np.cos(x), amp * w**4 * np.sin(x)]
    s = ref(t)
    for k, got in enumerate(s):
        np.testing.assert_allclose(got, expected[k], rtol=1e-13, atol=1e-12 * w**k)


def test_sine_broadcasts_scalars_and_defaults_phase_to_zero():
    ref = Sinusoid(0.0, [1.0, 2.0, 3.0], 0.5)
    assert ref.offset.shape == ref.amplitude.shape == ref.phase.shape == (3,)
    np.testing.assert_array_equal(ref(0.0).q, 0.0)
    np.testing.assert_allclose(ref(0.5).q, [1.0, 2.0, 3.0])  # quarter period


# --- shape, __call__ and order -------------------------------------------------------------------

@pytest.mark.parametrize("name", list(REFERENCES))
def test_call_gives_all_five_derivatives(name):
    ref = REFERENCES[name]
    for order in range(5):
        assert ref.derivatives(1.0, order).shape == (order + 1, 3)
    sample = ref(1.0)
    assert isinstance(sample, RefSample) and len(sample) == 5
    assert all(x is not None and x.shape == (3,) for x in sample)
    np.testing.assert_array_equal(np.stack(sample), ref.derivatives(1.0, 4))


@pytest.mark.parametrize("name", list(REFERENCES))
@pytest.mark.parametrize("order", [-1, 5, 7])
def test_order_out_of_range_raises(name, order):
    with pytest.raises(ValueError, match="order"):
        REFERENCES[name].derivatives(1.0, order)


# --- bad inputs --------------------------------------------------------------------------------

@pytest.mark.parametrize("cls", [Cubic, Quintic, Septic])
@pytest.mark.parametrize("duration", [0.0, -1.0, float("nan"), float("inf"), "long", [1.0, 2.0]])
def test_bad_duration(cls, duration):
    with pytest.raises(InputError) as info:
        cls([0.0], [1.0], duration)
    assert info.value.field == "reference.duration"


@pytest.mark.parametrize("cls", [Cubic, Quintic, Septic])
def test_bad_positions(cls):
    with pytest.raises(InputError) as info:
        cls([0.0, 0.0], [1.0, 1.0, 1.0], 1.0)
    assert info.value.field == "reference.q1"
    with pytest.raises(InputError) as info:
        cls([0.0, float("nan")], 1.0, 1.0)
    assert info.value.field == "reference.q0"
    with pytest.raises(InputError) as info:
        cls(0.0, "up", 1.0)
    assert info.value.field == "reference.q1"


@pytest.mark.parametrize("frequency", [0.0, -2.0, float("nan"), None])
def test_bad_frequency(frequency):
    with pytest.raises(InputError) as info:
        Sinusoid(0.0, 1.0, frequency)
    assert info.value.field == "reference.frequency"


def test_bad_sine_sizes():
    with pytest.raises(InputError) as info:
        Sinusoid([0.0, 0.0], [1.0, 1.0, 1.0], 1.0)
    assert info.value.field == "reference.amplitude"
    with pytest.raises(InputError) as info:
        Sinusoid([0.0, 0.0], 1.0, 1.0, [0.0, 0.0, 0.0])
    assert info.value.field == "reference.phase"


# --- the factory -------------------------------------------------------------------------------

@pytest.mark.parametrize("kind, cls", [("cubic", Cubic), ("quintic", Quintic), ("septic", Septic)])
def test_factory_rest_to_rest(kind, cls):
    ref = make_reference(kind, 3, q0=0.0, q1=[1.0, 2.0, 3.0], duration=2.0)
    assert type(ref) is cls
    np.testing.assert_array_equal(ref.q0, np.zeros(3))
    np.testing.assert_array_equal(ref.derivatives(0.7, 4), cls(np.zeros(3), [1.0, 2.0, 3.0], 2.0).derivatives(0.7, 4))


def test_factory_cubic_matches_paper_reference():
    ref = make_reference("cubic", 3, q0=0, q1=np.pi / 2, duration=20)
    for t in (0.0, 7.0, 20.0, 30.0):
        np.testing.assert_array_equal(ref.derivatives(t, 4), paper_reference().derivatives(t, 4))


def test_factory_sine():
    ref = make_reference("sine", 2, offset=0.5, amplitude=[1.0, 2.0], frequency=0.25)
    assert type(ref) is Sinusoid
    np.testing.assert_array_equal(ref.offset, [0.5, 0.5])
    np.testing.assert_array_equal(ref.phase, [0.0, 0.0])
    ref = make_reference("sine", 2, offset=0.0, amplitude=1.0, frequency=1.0, phase=[0.0, np.pi / 2])
    np.testing.assert_allclose(ref(0.0).q, [0.0, 1.0], atol=1e-15)


@pytest.mark.parametrize("kind, params, field", [
    ("cubic", dict(q0=[0.0, 0.0], q1=1.0, duration=1.0), "reference.q0"),
    ("septic", dict(q0=0.0, q1=[1.0] * 4, duration=1.0), "reference.q1"),
    ("sine", dict(offset=0.0, amplitude=[1.0, 1.0], frequency=1.0), "reference.amplitude"),
    ("sine", dict(offset=0.0, amplitude=1.0, frequency=1.0, phase=[0.0] * 5), "reference.phase"),
    ("sine", dict(offset=[[0.0]] * 3, amplitude=1.0, frequency=1.0), "reference.offset"),
])
def test_factory_wrong_sizes(kind, params, field):
    with pytest.raises(InputError, match="1 or 3 values|flat list") as info:
        make_reference(kind, 3, **params)
    assert info.value.field == field


def test_factory_unknown_kind_lists_the_valid_ones():
    with pytest.raises(InputError) as info:
        make_reference("trapezoid", 3, q0=0.0, q1=1.0, duration=1.0)
    assert info.value.field == "reference.kind"
    for kind in ("cubic", "quintic", "septic", "sine"):
        assert kind in str(info.value)


@pytest.mark.parametrize("kind, params, field", [
    ("cubic", dict(q0=0.0, q1=1.0, duration=1.0, frequency=2.0), "reference.frequency"),
    ("quintic", dict(q0=0.0, q1=1.0, duration=1.0, qf=2.0), "reference.qf"),
    ("sine", dict(offset=0.0, amplitude=1.0, frequency=1.0, duration=5.0), "reference.duration"),
    ("cubic", dict(q0=0.0, duration=1.0), "reference.q1"),
    ("sine", dict(offset=0.0, amplitude=1.0), "reference.frequency"),
    ("septic", dict(q0=0.0, q1=1.0, duration=-1.0), "reference.duration"),
    ("sine", dict(offset=0.0, amplitude=1.0, frequency=0.0), "reference.frequency"),
])
def test_factory_bad_parameters_name_the_field(kind, params, field):
    with pytest.raises(InputError) as info:
        make_reference(kind, 2, **params)
    assert info.value.field == field


@pytest.mark.parametrize("n", [0, -1, 2.0, True])
def test_factory_bad_n(n):
    with pytest.raises(InputError) as info:
        make_reference("cubic", n, q0=0.0, q1=1.0, duration=1.0)
    assert info.value.field == "reference.n"


def test_docstring_examples():
    assert doctest.testmod(reference_module).failed == 0


# --- the Fourier series ------------------------------------------------------------------------------

@pytest.mark.parametrize("t", [0.0, 0.41, 1.7, -3.2])
def test_fourier_derivatives_closed_form_and_period(t):
    ref = REFERENCES["fourier"]
    w = 2 * np.pi / ref.period
    d = ref.derivatives(t, 4)
    for m in range(5):
        expected = sum((k * w) ** m * (ref.sin[:, k - 1] * np.sin(k * w * t + m * np.pi / 2)
                                       + ref.cos[:, k - 1] * np.cos(k * w * t + m * np.pi / 2)) for k in (1, 2, 3))
        np.testing.assert_allclose(d[m], expected + (ref.offset if m == 0 else 0.0), rtol=1e-12, atol=1e-12 * w**m)
    np.testing.assert_allclose(ref.derivatives(t + 3 * ref.period, 4), d, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("order", range(5))
def test_fourier_traced_law_on_numbers_equals_its_numpy_reference(order):
    """The law the compiled loops trace, run on NumPy arrays, against :meth:`derivatives`
    (written separately); the compiled loop itself is held to the NumPy loop in
    tests/test_identify.py."""
    from types import SimpleNamespace

    ref = REFERENCES["fourier"]
    p = SimpleNamespace(**ref.compiled().values)
    for t in (0.0, 0.9, 5.3):
        np.testing.assert_allclose(ref.law(t, p, order), ref.derivatives(t, 4)[order], rtol=1e-12, atol=1e-12)


def test_fourier_broadcasts_one_row_and_scalars():
    ref = make_reference("fourier", 3, period=4.0, sin=[0.1, 0.2], offset=[0.0, 0.5, 1.0])
    assert ref.sin.shape == ref.cos.shape == (3, 2) and ref.harmonics == 2
    np.testing.assert_array_equal(ref.cos, 0.0)
    np.testing.assert_allclose(ref(0.0).q, [0.0, 0.5, 1.0])


@pytest.mark.parametrize("kwargs, field", [
    (dict(period=0.0, sin=[0.1]), "reference.period"),
    (dict(period=1.0, sin=[[[0.1]]]), "reference.sin"),
    (dict(period=1.0, sin=[0.1, float("nan")]), "reference.sin"),
    (dict(period=1.0, sin=[[0.1], [0.2], [0.3], [0.4]]), "reference.sin"),
    (dict(period=1.0), "reference.sin"),
])
def test_fourier_bad_parameters_name_the_field(kwargs, field):
    with pytest.raises(InputError) as info:
        make_reference("fourier", 3, **kwargs)
    assert info.value.field == field
