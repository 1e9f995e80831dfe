"""The passivity-based tracking law (control/passivity.py, Lozano & Brogliato 1992, Lemma 2),
checked against its own theorem: along the closed loop, with B = 0 and an exact model, its
Lyapunov function V = 1/2 v1' D v1 + 1/2 v2' J_l v2 + 1/2 s' K s decreases at exactly
V' = -v1' K1 v1 - v2' K2 v2 (Appendix B, eq. B.9, with gains K1, K2)."""

import numpy as np

from flexjoint import load_scenario
from flexjoint import simulate
from flexjoint.model.dynamics import coriolis_matrix, mass_and_bias, mass_matrix
from flexjoint.model.presets import paper_rigid_arm


def test_the_christoffel_product_by_polarisation():
    """C(q, q') b = [h(q, q' + b) - h(q, q' - b)] / 4, the identity the law uses."""
    arm = paper_rigid_arm()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, dq, b = rng.uniform(-1.5, 1.5, (3, 3))
        want = coriolis_matrix(arm, q, dq) @ b
        got = (mass_and_bias(arm, q, dq + b)[1] - mass_and_bias(arm, q, dq - b)[1]) / 4
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_lyapunov_function_decreases_as_the_theorem_says():
    from flexjoint.model.reference import paper_reference

    lam, k1, k2 = 20.0, np.array([1.0, 2.0, 3.0]), 1.5
    sc = load_scenario("paper-sim1", {"controller": {"kind": "pbc", "pbc_lambda": lam, "pbc_k1": k1.tolist(),
                                                     "pbc_k2": k2}, "drive.B": 0.0, "initial.q": [0.1, -0.2, 0.3],
                                      "simulation.t_final": 0.4, "simulation.dt": 1e-4, "simulation.output_dt": 1e-4})
    res = simulate(sc)
    assert res.status == "ok" and res.meta["loop"] == "compiled"
    rigid = paper_rigid_arm()
    r, jm, k = (np.broadcast_to(np.asarray(v, dtype=float), (3,)) for v in (sc.drive.r, sc.drive.J, sc.drive.K))
    jl = jm / r**2
    t, q, dq, w = res.t, res.q, res.dq, res.weights["w"][..., 0]
    phi = r * res.theta
    d = np.array([paper_reference().derivatives(ti, 4) for ti in t])  # (N, 5, n)
    # rebuilt from the saved states with NumPy dynamics (the Christoffel C of dynamics.py),
    # independently of the compiled law: v1, the motor error q~2 = phi - phi_d of eq. (6), v2
    e1 = q - d[:, 0]
    v1 = dq - d[:, 1] + lam * e1
    e2 = np.empty_like(e1)
    for i in range(t.size):
        a = d[i, 2] - lam * (dq[i] - d[i, 1])
        b = d[i, 1] - lam * e1[i]
        tau_r = (mass_matrix(rigid, q[i]) @ a + coriolis_matrix(rigid, q[i], dq[i]) @ b
                 + mass_and_bias(rigid, q[i], np.zeros(3))[1])
        e2[i] = phi[i] - ((tau_r - k1 * v1[i]) / k + d[i, 0] - lam * w[i])
    v2 = np.gradient(e2, t, axis=0) + lam * e2
    s = (e1 - e2) + lam * w  # the integral of (v1 - v2)
    big_v = np.array([0.5 * v1[i] @ mass_matrix(rigid, q[i]) @ v1[i] + 0.5 * v2[i] @ (jl * v2[i])
                      + 0.5 * s[i] @ (k * s[i]) for i in range(t.size)])
    rate = -(np.sum(k1 * v1**2, axis=1) + np.sum(k2 * v2**2, axis=1))
    inner = slice(10, -10)
    assert big_v[-1] < 0.8 * big_v[0] and np.all(np.diff(big_v[inner]) <= 0)
    np.testing.assert_allclose(np.gradient(big_v, t)[inner], rate[inner], rtol=2e-3,
                               atol=2e-3 * np.abs(rate[inner]).max())


def test_it_tracks_on_the_paper_arm():
    res = simulate(load_scenario("paper-sim1", {"controller": {"kind": "pbc"}, "simulation.t_final": 2.0}))
    assert res.status == "ok" and res.metrics["max_abs_error"][1] < 1e-3


def test_from_a_large_initial_error_on_a_soft_arm_the_error_goes_to_zero():
    """"Global" in the law's title: from 0.3 rad of error on every joint, on joints 15x softer than
    the paper arm's (K = 1e3 N m/rad), the tracking error decays to zero (measured: 0.3 rad at
    t = 0, max |e| 0.0093 rad over t >= 2 s, 5e-4 rad over t >= 3.5 s)."""
    res = simulate(load_scenario("paper-sim1", {
        "controller": {"kind": "pbc", "pbc_lambda": 10.0, "pbc_k1": 30.0, "pbc_k2": 1.0}, "drive.K": 1e3,
        "initial.q": [0.3, 0.3, 0.3], "simulation.t_final": 4.0}), warn=False)
    assert res.status == "ok"
    e = np.abs(res.e)
    np.testing.assert_allclose(e[0], 0.3)
    windows = [e[(res.t >= a) & (res.t < a + 0.5)].max() for a in np.arange(0.5, 4.0, 0.5)]
    assert all(later < earlier for earlier, later in zip(windows, windows[1:])), windows
    assert windows[-1] < 1e-3
