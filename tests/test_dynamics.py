"""Rigid-body dynamics of :mod:`flexjoint.model.dynamics` (eq. (1) of the paper,
D(q) q'' + C(q, q') q' + G(q) = tau) and its compiled twin :mod:`flexjoint.model.kernels`.

Checked three independent ways:

- against Pinocchio (CRBA, Coriolis matrix, generalised gravity, RNEA, ABA), through the
  test-only model builder ``tests/pinocchio_oracle.py``;
- against the textbook closed form of the planar two-link arm (Spong, Hutchinson &
  Vidyasagar, *Robot Modeling and Control*, sec. 7.4);
- against structural identities that any correct implementation satisfies (RNEA vs. the
  Lagrangian terms, skew-symmetry of D' - 2C, symmetry of the Christoffel form, G = dV/dq).
"""

from __future__ import annotations

import copy
import dataclasses
import inspect

import numpy as np
import pinocchio as pin  # CI installs `pin` (the [test] extra); no silent skip
import pytest
from helpers import assert_close
from pinocchio_oracle import to_pinocchio

from flexjoint import dynamics, presets
from flexjoint.model import kernels
from flexjoint.model.arm import FlexibleArm, RigidArm

N_STATES = 20
RTOL_ORACLE = 1e-9


# ----------------------------------------------------------------------------- helpers


def random_state(n, seed):
    """A seeded random (q, q', q'', tau): angles over the full circle, rates of order 1-2 rad/s."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, n)
    dq = 2.0 * rng.normal(size=n)
    ddq = rng.normal(size=n)
    tau = 10.0 * rng.normal(size=n)
    return q, dq, ddq, tau


ORACLE_ARMS = {
    "paper": presets.paper_rigid_arm,
    "puma560-3": presets.puma560_three_links,
    "random5-s0": lambda: presets.random_arm(5, 0),
    "random5-s1": lambda: presets.random_arm(5, 1),
    "random5-s7": lambda: presets.random_arm(5, 7),
}

IDENTITY_ARMS = {
    "paper": presets.paper_rigid_arm,
    "random4-s3": lambda: presets.random_arm(4, 3),
    "random5-s11": lambda: presets.random_arm(5, 11),
}


@pytest.fixture(params=list(ORACLE_ARMS), scope="module")
def oracle_arm(request):
    arm = ORACLE_ARMS[request.param]()
    model = to_pinocchio(arm)
    return arm, model, model.createData()


@pytest.fixture(params=list(IDENTITY_ARMS), scope="module")
def arm(request):
    return IDENTITY_ARMS[request.param]()


# ----------------------------------------------------------------------------- 1. Pinocchio oracle


def test_oracle_matches_pinocchio_on_all_terms(oracle_arm):
    """D vs pin.crba, C vs pin.computeCoriolisMatrix, G vs pin.computeGeneralizedGravity,
    RNEA vs pin.rnea and forward dynamics vs pin.aba, on 20 seeded random states."""
    arm, model, data = oracle_arm
    for seed in range(N_STATES):
        q, dq, ddq, tau = random_state(arm.n, seed)
        m_pin = pin.crba(model, data, q)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T  # crba fills the upper triangle only
        c_pin = pin.computeCoriolisMatrix(model, data, q, dq).copy()
        g_pin = pin.computeGeneralizedGravity(model, data, q).copy()
        tau_pin = pin.rnea(model, data, q, dq, ddq).copy()
        ddq_pin = pin.aba(model, data, q, dq, tau).copy()

        tag = f"{arm.name} seed {seed}"
        assert_close(dynamics.mass_matrix(arm, q), m_pin, RTOL_ORACLE, f"D {tag}")
        assert_close(dynamics.coriolis_matrix(arm, q, dq), c_pin, RTOL_ORACLE, f"C {tag}")
        assert_close(dynamics.gravity(arm, q), g_pin, RTOL_ORACLE, f"G {tag}")
        assert_close(dynamics.inverse_dynamics(arm, q, dq, ddq), tau_pin, RTOL_ORACLE, f"RNEA {tag}")
        assert_close(dynamics.forward_dynamics(arm, q, dq, tau), ddq_pin, RTOL_ORACLE, f"ABA {tag}")
        d_, c_, g_ = dynamics.rigid_terms(arm, q, dq)
        assert_close(d_, m_pin, RTOL_ORACLE, f"rigid_terms D {tag}")
        assert_close(c_, c_pin, RTOL_ORACLE, f"rigid_terms C {tag}")
        assert_close(g_, g_pin, RTOL_ORACLE, f"rigid_terms G {tag}")


def test_compiled_mass_and_bias_matches_pinocchio_and_numpy(oracle_arm):
    """kernels.mass_and_bias returns (D, C q' + G): Pinocchio to 1e-9, the NumPy reference
    dynamics.mass_and_bias to 1e-12."""
    arm, model, data = oracle_arm
    for seed in range(N_STATES):
        q, dq, _, _ = random_state(arm.n, seed)
        m_pin = pin.crba(model, data, q)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        h_pin = pin.rnea(model, data, q, dq, np.zeros(arm.n)).copy()
        h_pin_split = pin.computeCoriolisMatrix(model, data, q, dq) @ dq + pin.computeGeneralizedGravity(model, data, q)

        m_k, h_k = kernels.mass_and_bias(arm, q, dq)
        m_np, h_np = dynamics.mass_and_bias(arm, q, dq)
        tag = f"{arm.name} seed {seed}"
        assert_close(m_k, m_pin, RTOL_ORACLE, f"kernel D {tag}")
        assert_close(h_k, h_pin, RTOL_ORACLE, f"kernel h {tag}")
        assert_close(h_k, h_pin_split, RTOL_ORACLE, f"kernel h vs C q' + G {tag}")
        assert_close(m_np, m_pin, RTOL_ORACLE, f"numpy D {tag}")
        assert_close(h_np, h_pin, RTOL_ORACLE, f"numpy h {tag}")
        assert_close(m_k, m_np, 1e-12, f"kernel vs numpy D {tag}")
        assert_close(h_k, h_np, 1e-12, f"kernel vs numpy h {tag}")


# ----------------------------------------------------------------------------- 2. closed form


PLANAR_DEFAULTS = {name: p.default for name, p in inspect.signature(presets.planar_two_link).parameters.items()}
PLANAR_CASES = {
    "defaults": PLANAR_DEFAULTS,
    "custom": dict(l1=0.7, l2=1.1, m1=3.2, m2=0.9, lc1=0.25, lc2=0.6, izz1=0.05, izz2=0.3),
}


def planar_closed_form(p, q, dq, g=9.81):
    """D, C and G of the planar two-link arm, Spong, Hutchinson & Vidyasagar, sec. 7.4.

    q1 from the x0 axis, q2 relative to link 1, gravity g along -y0; h = m2 l1 lc2 sin q2 and
    C = [[-h q2', -h (q1' + q2')], [h q1', 0]] (the Christoffel-symbol form).
    """
    l1, m1, m2, lc1, lc2, i1, i2 = (p[k] for k in ("l1", "m1", "m2", "lc1", "lc2", "izz1", "izz2"))
    c2 = np.cos(q[1])
    d11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + i1 + i2
    d12 = m2 * (lc2**2 + l1 * lc2 * c2) + i2
    d22 = m2 * lc2**2 + i2
    h = m2 * l1 * lc2 * np.sin(q[1])
    c = np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])
    c12 = np.cos(q[0] + q[1])
    grav = np.array([(m1 * lc1 + m2 * l1) * g * np.cos(q[0]) + m2 * lc2 * g * c12, m2 * lc2 * g * c12])
    return np.array([[d11, d12], [d12, d22]]), c, grav


@pytest.mark.parametrize("case", list(PLANAR_CASES))
def test_planar_two_link_matches_spong_closed_form(case):
    """presets.planar_two_link vs the textbook D(q), C(q, q'), C q' and G(q) (Spong et al.,
    sec. 7.4). The x/y moments (1e-3) do not enter planar motion about z."""
    p = {**PLANAR_DEFAULTS, **PLANAR_CASES[case]}
    arm = presets.planar_two_link(**p)
    assert np.allclose(arm.gravity, [0.0, -9.81, 0.0])
    for seed in range(N_STATES):
        q, dq, _, _ = random_state(2, seed)
        d_ref, c_ref, g_ref = planar_closed_form(p, q, dq)
        assert_close(dynamics.mass_matrix(arm, q), d_ref, 1e-12, f"D seed {seed}")
        assert_close(dynamics.coriolis_matrix(arm, q, dq), c_ref, 1e-12, f"C seed {seed}")
        assert_close(dynamics.coriolis_matrix(arm, q, dq) @ dq, c_ref @ dq, 1e-12, f"C q' seed {seed}")
        assert_close(dynamics.gravity(arm, q), g_ref, 1e-12, f"G seed {seed}")
        assert_close(dynamics.inverse_dynamics(arm, q, dq, np.zeros(2)), c_ref @ dq + g_ref, 1e-12,
                     f"RNEA bias seed {seed}")


def test_planar_two_link_horizontal_gravity_by_hand():
    """At q = 0 both links are horizontal: G = g (m1 lc1 + m2 l1 + m2 lc2, m2 lc2); at
    q = (pi/2, 0) they hang vertically upward and G = 0."""
    p = PLANAR_DEFAULTS
    arm = presets.planar_two_link()
    g = 9.81
    expected = g * np.array([p["m1"] * p["lc1"] + p["m2"] * (p["l1"] + p["lc2"]), p["m2"] * p["lc2"]])
    np.testing.assert_allclose(dynamics.gravity(arm, np.zeros(2)), expected, rtol=1e-13)
    np.testing.assert_allclose(dynamics.gravity(arm, np.array([np.pi / 2, 0.0])), 0.0, atol=1e-13)


# ----------------------------------------------------------------------------- 3. identities


def test_mass_matrix_columns_equal_rnea_differences(arm):
    """D e_j = ID(q, 0, e_j) - ID(q, 0, 0): the RNEA pass is independent of the Jacobian D."""
    n = arm.n
    for seed in range(N_STATES):
        q, _, _, _ = random_state(n, seed)
        mass = dynamics.mass_matrix(arm, q)
        base = dynamics.inverse_dynamics(arm, q, np.zeros(n), np.zeros(n))
        for j in range(n):
            col = dynamics.inverse_dynamics(arm, q, np.zeros(n), np.eye(n)[j]) - base
            assert_close(mass[:, j], col, 1e-12, f"column {j} seed {seed}")


def test_gravity_and_bias_equal_rnea(arm):
    """G(q) = ID(q, 0, 0) and C(q, q') q' + G(q) = ID(q, q', 0); full ID = D q'' + C q' + G."""
    n = arm.n
    for seed in range(N_STATES):
        q, dq, ddq, _ = random_state(n, seed)
        grav = dynamics.gravity(arm, q)
        cor = dynamics.coriolis_matrix(arm, q, dq)
        mass = dynamics.mass_matrix(arm, q)
        assert_close(grav, dynamics.inverse_dynamics(arm, q, np.zeros(n), np.zeros(n)), 1e-12, f"G seed {seed}")
        assert_close(cor @ dq + grav, dynamics.inverse_dynamics(arm, q, dq, np.zeros(n)), 1e-12, f"h seed {seed}")
        assert_close(mass @ ddq + cor @ dq + grav, dynamics.inverse_dynamics(arm, q, dq, ddq), 1e-12,
                     f"ID seed {seed}")


def test_forward_dynamics_inverts_inverse_dynamics(arm):
    """FD(q, q', ID(q, q', q'')) = q'' and ID(q, q', FD(q, q', tau)) = tau."""
    n = arm.n
    for seed in range(N_STATES):
        q, dq, ddq, tau = random_state(n, seed)
        assert_close(dynamics.forward_dynamics(arm, q, dq, dynamics.inverse_dynamics(arm, q, dq, ddq)), ddq,
                     1e-10, f"FD(ID) seed {seed}")
        assert_close(dynamics.inverse_dynamics(arm, q, dq, dynamics.forward_dynamics(arm, q, dq, tau)), tau,
                     1e-10, f"ID(FD) seed {seed}")


def test_mass_matrix_rate_minus_two_c_is_skew(arm):
    """D'(q) - 2 C(q, q') is skew-symmetric, equivalently D' = C + C^T (the passivity property
    the paper's Lyapunov design relies on), with D' = dD/dq . q' by central differences."""
    n = arm.n
    step = 1e-6
    for seed in range(N_STATES):
        q, dq, _, _ = random_state(n, seed)
        d_dot = (dynamics.mass_matrix(arm, q + step * dq) - dynamics.mass_matrix(arm, q - step * dq)) / (2 * step)
        cor = dynamics.coriolis_matrix(arm, q, dq)
        skew = d_dot - 2 * cor
        scale = max(1.0, np.linalg.norm(d_dot), np.linalg.norm(cor))
        assert np.linalg.norm(skew + skew.T) <= 1e-6 * scale, f"seed {seed}: |N + N^T| = {np.linalg.norm(skew + skew.T):.2e}"
        assert np.linalg.norm(d_dot - cor - cor.T) <= 1e-6 * scale


def test_coriolis_matrix_christoffel_symmetry(arm):
    """C(q, x) y = C(q, y) x, the symmetry of the Christoffel symbols c_ijk = c_ikj."""
    n = arm.n
    for seed in range(N_STATES):
        q, x, y, _ = random_state(n, seed)
        assert_close(dynamics.coriolis_matrix(arm, q, x) @ y, dynamics.coriolis_matrix(arm, q, y) @ x, 1e-12,
                     f"seed {seed}")
        # C is linear in q' (the first-order terms of the Christoffel form)
        assert_close(dynamics.coriolis_matrix(arm, q, 2.0 * x - 0.5 * y),
                     2.0 * dynamics.coriolis_matrix(arm, q, x) - 0.5 * dynamics.coriolis_matrix(arm, q, y),
                     1e-12, f"linearity seed {seed}")


def test_mass_matrix_symmetric_positive_definite(arm):
    """D(q) = D(q)^T > 0, and the kinetic energy 0.5 q'^T D q' is positive."""
    n = arm.n
    for seed in range(N_STATES):
        q, dq, _, _ = random_state(n, seed)
        mass = dynamics.mass_matrix(arm, q)
        np.testing.assert_allclose(mass, mass.T, rtol=0, atol=1e-14 * np.abs(mass).max())
        assert np.linalg.eigvalsh(mass).min() > 0
        np.linalg.cholesky(mass)
        ke = dynamics.kinetic_energy(arm, q, dq)
        assert ke > 0
        assert ke == pytest.approx(0.5 * dq @ mass @ dq, rel=1e-14)


def test_gravity_is_gradient_of_potential_energy(arm):
    """G(q) = dV/dq with V = -sum_i m_i g . p_ci (central differences, step 1e-6)."""
    n = arm.n
    step = 1e-6
    for seed in range(N_STATES):
        q, _, _, _ = random_state(n, seed)
        grad = np.array([(dynamics.potential_energy(arm, q + step * e) - dynamics.potential_energy(arm, q - step * e))
                         / (2 * step) for e in np.eye(n)])
        assert_close(dynamics.gravity(arm, q), grad, 1e-6, f"seed {seed}")


# ----------------------------------------------------------------------------- 4. purity


def _model_arrays(rigid: RigidArm):
    arrays = {"gravity": rigid.gravity}
    for name, value in vars(rigid).items():
        if isinstance(value, np.ndarray):
            arrays[name] = value
    for i, link in enumerate(rigid.links):
        arrays[f"links[{i}].com"] = link.com
        arrays[f"links[{i}].inertia"] = link.inertia
    return arrays


def test_model_arrays_are_read_only_and_models_frozen():
    """Models are immutable: every array is read-only and attributes cannot be reassigned."""
    flex = presets.paper_arm()
    rigid = flex.rigid
    with pytest.raises(ValueError):
        rigid.links[0].com[0] = 1.0
    with pytest.raises(ValueError):
        rigid.links[1].inertia[0, 0] = 1.0
    with pytest.raises(ValueError):
        rigid.gravity[2] = 0.0
    for name, value in _model_arrays(rigid).items():
        assert not value.flags.writeable, name
    for name in ("r", "J", "B", "K"):
        with pytest.raises(ValueError):
            getattr(flex.drive, name)[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        rigid.links[0].mass = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        rigid.gravity = np.zeros(3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        flex.drive = None


def test_user_arrays_are_copied_into_the_model():
    """A Link copies its com/inertia: changing the caller's array later cannot change the model."""
    com = np.array([0.1, 0.2, 0.3])
    inertia = np.diag([0.1, 0.2, 0.3])
    link = presets.paper_rigid_arm().links[0]
    link = dataclasses.replace(link, com=com, inertia=inertia)
    com[0] = 99.0
    inertia[0, 0] = 99.0
    assert link.com[0] == 0.1
    assert link.inertia[0, 0] == 0.1


@pytest.mark.parametrize("make", [presets.paper_rigid_arm, lambda: presets.random_arm(5, 2)])
def test_dynamics_functions_are_pure(make):
    """No function changes the model or its inputs, and results do not alias shared state:
    writing into a result leaves the next call's result unchanged."""
    arm = make()
    snapshot = copy.deepcopy({k: v.copy() for k, v in _model_arrays(arm).items()})
    q, dq, ddq, tau = random_state(arm.n, 5)
    inputs = (q, dq, ddq, tau)
    saved = [x.copy() for x in inputs]

    calls = {
        "mass_matrix": lambda: dynamics.mass_matrix(arm, q),
        "coriolis_matrix": lambda: dynamics.coriolis_matrix(arm, q, dq),
        "gravity": lambda: dynamics.gravity(arm, q),
        "rigid_terms": lambda: dynamics.rigid_terms(arm, q, dq),
        "inverse_dynamics": lambda: dynamics.inverse_dynamics(arm, q, dq, ddq),
        "mass_and_bias": lambda: dynamics.mass_and_bias(arm, q, dq),
        "kernels.mass_and_bias": lambda: kernels.mass_and_bias(arm, q, dq),
        "forward_dynamics": lambda: dynamics.forward_dynamics(arm, q, dq, tau),
        "potential_energy": lambda: dynamics.potential_energy(arm, q),
        "kinetic_energy": lambda: dynamics.kinetic_energy(arm, q, dq),
        "end_effector": lambda: dynamics.end_effector(arm, q),
    }
    for name, call in calls.items():
        first = call()
        first_copy = copy.deepcopy(first)
        # scribble over every returned array, then call again
        for out in (first if isinstance(first, tuple) else (first,)):
            if isinstance(out, np.ndarray) and out.flags.writeable:
                out[...] = np.nan
            elif isinstance(out, np.ndarray):  # a shared (cached) result must refuse writes
                with pytest.raises(ValueError, match="read-only"):
                    out[...] = np.nan
        second = call()
        for a, b in zip(first_copy if isinstance(first_copy, tuple) else (first_copy,),
                        second if isinstance(second, tuple) else (second,)):
            np.testing.assert_array_equal(a, b, err_msg=name)
        for x, x0 in zip(inputs, saved):
            np.testing.assert_array_equal(x, x0, err_msg=f"{name} changed an input")
    for name, value in _model_arrays(arm).items():
        np.testing.assert_array_equal(value, snapshot[name], err_msg=f"model array {name} changed")


def test_dynamics_accept_lists():
    """Inputs are converted with np.asarray: plain lists give the same results as arrays."""
    arm = presets.paper_rigid_arm()
    q, dq, ddq, tau = random_state(arm.n, 9)
    np.testing.assert_array_equal(dynamics.mass_matrix(arm, list(q)), dynamics.mass_matrix(arm, q))
    np.testing.assert_array_equal(dynamics.inverse_dynamics(arm, list(q), list(dq), list(ddq)),
                                  dynamics.inverse_dynamics(arm, q, dq, ddq))
    np.testing.assert_array_equal(dynamics.forward_dynamics(arm, list(q), list(dq), list(tau)),
                                  dynamics.forward_dynamics(arm, q, dq, tau))


# ----------------------------------------------------------------------------- 5. the paper arm


def test_paper_arm_static_gravity_at_home():
    """At q = 0 links 2 and 3 are horizontal (docs/paper-notes.md: about 155 and 28 N m). By hand:
    joint 2 carries g (m2 (a2 - 0.51) + m3 (a2 + a3 - 0.67)), joint 3 g m3 (a3 - 0.67),
    joint 1 nothing (its axis is vertical)."""
    arm = presets.paper_rigid_arm()
    g = 9.81
    by_hand = np.array([0.0,
                        g * (18.18 * (0.76 - 0.51) + 10.99 * (0.76 + 0.93 - 0.67)),
                        g * 10.99 * (0.93 - 0.67)])
    grav = dynamics.gravity(arm, np.zeros(3))
    np.testing.assert_allclose(grav, by_hand, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(grav, [0.0, 154.55, 28.03], atol=0.01)


def test_flexible_paper_arm_works_in_all_dynamics_functions():
    """presets.paper_arm() (a FlexibleArm) and its .rigid part give identical dynamics."""
    flex = presets.paper_arm()
    assert isinstance(flex, FlexibleArm)
    rigid = flex.rigid
    assert isinstance(rigid, RigidArm) and rigid.n == 3
    q, dq, ddq, tau = random_state(3, 4)
    for model in (flex, rigid):
        pairs = [
            (dynamics.mass_matrix(model, q), dynamics.mass_matrix(rigid, q)),
            (dynamics.coriolis_matrix(model, q, dq), dynamics.coriolis_matrix(rigid, q, dq)),
            (dynamics.gravity(model, q), dynamics.gravity(rigid, q)),
            (dynamics.inverse_dynamics(model, q, dq, ddq), dynamics.inverse_dynamics(rigid, q, dq, ddq)),
            (dynamics.forward_dynamics(model, q, dq, tau), dynamics.forward_dynamics(rigid, q, dq, tau)),
            (dynamics.potential_energy(model, q), dynamics.potential_energy(rigid, q)),
            (dynamics.kinetic_energy(model, q, dq), dynamics.kinetic_energy(rigid, q, dq)),
            (dynamics.end_effector(model, q), dynamics.end_effector(rigid, q)),
            *zip(dynamics.rigid_terms(model, q, dq), dynamics.rigid_terms(rigid, q, dq)),
            *zip(dynamics.mass_and_bias(model, q, dq), dynamics.mass_and_bias(rigid, q, dq)),
            *zip(kernels.mass_and_bias(model, q, dq), dynamics.mass_and_bias(rigid, q, dq)),
        ]
        for a, b in pairs:
            assert np.all(np.isfinite(a))
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    assert flex.drive.n == 3
    np.testing.assert_allclose(dynamics.gravity(flex, np.zeros(3)), [0.0, 154.55, 28.03], atol=0.01)


def test_paper_arm_end_effector_at_home():
    """Forward kinematics of Table 2 at q = 0: the arm stretches along x0 at height d1."""
    arm = presets.paper_rigid_arm()
    np.testing.assert_allclose(dynamics.end_effector(arm, np.zeros(3)), [0.76 + 0.93, 0.0, 0.28], atol=1e-14)
