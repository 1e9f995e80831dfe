"""The compiled closed loop: RK4, plant, reference and controllers in one numba loop.

:func:`flexjoint.simulate.simulate_closed_loop` with ``engine="fast"`` hands a run to
:func:`run_fused` when every piece has a compiled form here: fixed-step RK4; every controller
flexjoint ships (eq. 17 feedback linearisation, the compensator (18)/(35), the decentralized law
(46)/(55) with their robust options, Tomei's PD in both forms, the singular-perturbation
composite law and Spong's exact linearisation), alone or summed; a cubic, quintic, septic or sine
reference; and the conditions (disturbance, seeded noise, saturation, sampled control, model
error, payload). Anything else (a user's own controller or reference, a disturbance callable,
adaptive solvers) runs in the Python loop, which calls the same compiled dynamics kernels. Both
loops evaluate the same equations in the same order; the tests hold the compiled loop to the
NumPy reference to 1e-9.

This is a first compiled engine, not a tuned one: the dynamics kernels still allocate small
arrays, and a step costs about 100 us on the paper arm.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .jets import rnea_jet_kernel
from .kernels import _mu_p, mass_bias_kernel, solve_spd

# controller part codes
FL, COMPENSATOR, DAFC, SP, PD, PDFF, EFL = 1, 2, 3, 4, 5, 6, 7
# disturbance codes
NO_DIST, CONST_DIST, STEP_DIST, SINE_DIST = 0, 1, 2, 3


@njit(cache=True)
def _reference(kind, rp, table, t, n, out):
    """q_ref and its derivatives to order 4 into out (5, n). kind 0: rest-to-rest (rp = q0,
    delta, [T]); kind 1: sine (rp = offset, amplitude, phase, [omega])."""
    if kind == 0:
        big_t = rp[2, 0]
        s = min(max(t, 0.0), big_t) / big_t
        inside = 0.0 <= t <= big_t
        for k in range(5):
            c = 0.0
            if k == 0 or inside:
                for j in range(table.shape[1]):
                    if table[k, j] != 0.0:
                        c = c + table[k, j] * s**j
                if k > 0:
                    c = c / big_t**k
            for i in range(n):
                out[k, i] = (rp[0, i] if k == 0 else 0.0) + rp[1, i] * c
    else:
        w = rp[3, 0]
        for i in range(n):
            arg = w * t + rp[2, i]
            sn, cs = math.sin(arg), math.cos(arg)
            out[0, i] = rp[1, i] * sn + rp[0, i]
            out[1, i] = rp[1, i] * w * cs
            out[2, i] = rp[1, i] * w**2 * -sn
            out[3, i] = rp[1, i] * w**3 * -cs
            out[4, i] = rp[1, i] * w**4 * sn


@njit(cache=True)
def _matvec(a, v):
    n = v.size
    out = np.zeros(n)
    for i in range(n):
        for k in range(n):
            out[i] += a[i, k] * v[k]
    return out


@njit(cache=True)
def _exact_linearization(fp, model, q, dq, th, dth, ref, mass, bias, u):
    """Spong's exact linearisation (see :mod:`flexjoint.control.exact_linearization`)."""
    n = q.size
    r, big_j, big_b, big_k = fp[0, :n], fp[1, :n], fp[2, :n], fp[3, :n]
    phi = r * th
    dphi = r * dth
    ddq = solve_spd(mass, big_k * (phi - q) - bias)
    j1 = np.empty((2, n))
    j2 = np.empty((2, n))
    j3 = np.empty((2, n))
    j1[0], j1[1] = q, dq
    j2[0], j2[1] = dq, ddq
    j3[0], j3[1] = ddq, 0.0
    a1 = rnea_jet_kernel(model[0], model[1], model[2], model[3], model[4], model[5], j1, j2, j3)[1]
    d3q = solve_spd(mass, big_k * (dphi - dq) - a1)
    k1 = np.empty((3, n))
    k2 = np.empty((3, n))
    k3 = np.empty((3, n))
    k1[0], k1[1], k1[2] = q, dq, 0.5 * ddq
    k2[0], k2[1], k2[2] = dq, ddq, 0.5 * d3q
    k3[0], k3[1], k3[2] = ddq, d3q, 0.0
    a2 = 2.0 * rnea_jet_kernel(model[0], model[1], model[2], model[3], model[4], model[5], k1, k2, k3)[2]
    c0, c1, c2, c3 = fp[4, 0], fp[4, 1], fp[4, 2], fp[4, 3]
    v = ref[4] + c3 * (ref[3] - d3q) + c2 * (ref[2] - ddq) + c1 * (ref[1] - dq) + c0 * (ref[0] - q)
    ddphi = ddq + (_matvec(mass, v) + a2) / big_k
    add = big_j / r * ddphi + big_b / r * dphi + r * big_k * (phi - q)
    for i in range(n):
        u[i] += add[i]


@njit(cache=True)
def _pd_gravity(fp, model, tracking, th, dth, ref, u):
    """Tomei's PD with gravity compensation, regulation or tracking form (see
    :mod:`flexjoint.control.pd_gravity`)."""
    n = th.size
    kp, kd, r, big_j, big_b, big_k = fp[0, :n], fp[1, :n], fp[2, :n], fp[3, :n], fp[4, :n], fp[5, :n]
    phi = r * th
    dphi = r * dth
    if not tracking:
        g = mass_bias_kernel(model[0], model[1], model[2], model[3], model[4], model[5], ref[0], np.zeros(n))[1]
        add = r * (kp * (ref[0] + g / big_k - phi) - kd * dphi + g)
        for i in range(n):
            u[i] += add[i]
        return
    j1 = np.empty((3, n))
    j2 = np.empty((3, n))
    j3 = np.empty((3, n))
    j1[0], j1[1], j1[2] = ref[0], ref[1], 0.5 * ref[2]
    j2[0], j2[1], j2[2] = ref[1], ref[2], 0.5 * ref[3]
    j3[0], j3[1], j3[2] = ref[2], ref[3], 0.5 * ref[4]
    tj = rnea_jet_kernel(model[0], model[1], model[2], model[3], model[4], model[5], j1, j2, j3)
    phi_ref = ref[0] + tj[0] / big_k
    dphi_ref = ref[1] + tj[1] / big_k
    ddphi_ref = ref[2] + 2.0 * tj[2] / big_k
    u_ff = big_j / r * ddphi_ref + big_b / r * dphi_ref + r * big_k * (phi_ref - ref[0])
    add = r * (kp * (phi_ref - phi) + kd * (dphi_ref - dphi)) + u_ff
    for i in range(n):
        u[i] += add[i]


@njit(cache=True)
def _fuzzy_part(w, x1, x2, scale1, scale2, sigma, p01, p11, gain, sign, leakage, bound, u, dz):
    """Adds w_j^T psi_j to u and writes sign * gain_j (x P_2) psi_j (robust-modified) to dz,
    eq. (24)-(25) with law (35) (sign -1) or (55) (sign +1)."""
    n = x1.size
    m1 = np.empty(3)
    m2 = np.empty(3)
    psi = np.empty(9)
    two_s2 = 2.0 * sigma * sigma
    for j in range(n):
        a = x1[j] / scale1
        b = x2[j] / scale2
        m1[0] = _mu_p(a)
        m1[1] = math.exp(-a * a / two_s2)
        m1[2] = _mu_p(-a)
        m2[0] = _mu_p(b)
        m2[1] = math.exp(-b * b / two_s2)
        m2[2] = _mu_p(-b)
        total = 0.0
        for i in range(3):
            for k in range(3):
                psi[3 * i + k] = m1[i] * m2[k]
                total += psi[3 * i + k]
        for l in range(9):
            psi[l] /= total
        out = 0.0
        for l in range(9):
            out += w[9 * j + l] * psi[l]
        u[j] += out
        xp2 = gain[j] * (x1[j] * p01 + x2[j] * p11)
        for l in range(9):
            dz[9 * j + l] = sign * (xp2 * psi[l]) - leakage * w[9 * j + l]
        if bound < math.inf:
            norm2 = 0.0
            outward = 0.0
            for l in range(9):
                norm2 += w[9 * j + l] * w[9 * j + l]
                outward += w[9 * j + l] * dz[9 * j + l]
            if norm2 >= bound * bound and outward > 0.0:
                for l in range(9):
                    dz[9 * j + l] -= outward / norm2 * w[9 * j + l]


@njit(cache=True)
def _control(t, s, noise, parts, fparams, zcut, model, plant_terms, ref, u, dz):
    """u and dz of the summed controller at time t, state s (plant part measured with noise)."""
    n = u.size
    q = s[:n] + noise[:n]
    dq = s[n:2 * n] + noise[n:2 * n]
    th = s[2 * n:3 * n] + noise[2 * n:3 * n]
    dth = s[3 * n:4 * n] + noise[3 * n:4 * n]
    for i in range(n):
        u[i] = 0.0
    for p in range(parts.size):
        code = parts[p]
        fp = fparams[p]
        a, b = zcut[p], zcut[p + 1]
        if code == PD or code == PDFF:
            _pd_gravity(fp, model, code == PDFF, th, dth, ref, u)
        elif code == FL or code == SP or code == EFL:
            if plant_terms[0].size > 0:
                mass, bias = plant_terms[0], plant_terms[1]
            else:
                mass, bias = mass_bias_kernel(model[0], model[1], model[2], model[3], model[4], model[5], q, dq)
            if code == EFL:
                _exact_linearization(fp, model, q, dq, th, dth, ref, mass, bias, u)
                continue
            v = np.empty(n)
            for i in range(n):
                v[i] = ref[2, i] + fp[1, i] * (ref[1, i] - dq[i]) + fp[0, i] * (ref[0, i] - q[i])
            for i in range(n):
                dv = 0.0
                for k in range(n):
                    dv += mass[i, k] * v[k]
                r = fp[2, i]
                ui = r * (dv + bias[i]) + fp[3, i] / r * v[i] + fp[4, i] / r * dq[i]
                if code == SP:
                    ui = ui + r * fp[5, i] * (dq[i] - r * dth[i])
                u[i] += ui
        else:
            x1 = np.empty(n)
            x2 = np.empty(n)
            if code == COMPENSATOR:
                for i in range(n):
                    x1[i] = th[i] - q[i] / fp[2, i]
                    x2[i] = dth[i] - dq[i] / fp[2, i]
                sign = -1.0
            else:
                for i in range(n):
                    x1[i] = ref[0, i] - q[i]
                    x2[i] = ref[1, i] - dq[i]
                sign = 1.0
            _fuzzy_part(s[4 * n + a:4 * n + b], x1, x2, fp[3, 0], fp[3, 1], fp[3, 2], fp[4, 0], fp[4, 1], fp[0],
                        sign, fp[5, 0], fp[5, 1], u, dz[a:b])


@njit(cache=True)
def _rhs(t, s, u_given, use_given, noise, plant, drive, parts, fparams, zcut, model, share, dist_kind, dist,
         tau_max, rkind, rp, table, ref, u_out, ds):
    """Plant state derivative (eq. 4-5) into ds[:4n] and, unless ``use_given`` (sampled control:
    u_given is held), the controller's torque into u_out (saturated) and its dz into ds[4n:]."""
    n = drive.shape[1]
    q = s[:n]
    dq = s[n:2 * n]
    mass, bias = mass_bias_kernel(plant[0], plant[1], plant[2], plant[3], plant[4], plant[5], q, dq)
    if use_given:
        for i in range(n):
            u_out[i] = u_given[i]
    else:
        _reference(rkind, rp, table, t, n, ref)
        empty = np.empty((0, 0))
        if share:
            _control(t, s, noise, parts, fparams, zcut, model, (mass, bias), ref, u_out, ds[4 * n:])
        else:
            _control(t, s, noise, parts, fparams, zcut, model, (empty, np.empty(0)), ref, u_out, ds[4 * n:])
        for i in range(n):
            u_out[i] = min(max(u_out[i], -tau_max[i]), tau_max[i])
    rhs = np.empty(n)
    for i in range(n):
        r, big_k = drive[0, i], drive[3, i]
        spring = big_k * (r * s[2 * n + i] - q[i])
        phi = 0.0
        if dist_kind == CONST_DIST:
            phi = dist[0, i]
        elif dist_kind == STEP_DIST:
            phi = dist[0, i] if t >= dist[1, 0] else 0.0
        elif dist_kind == SINE_DIST:
            phi = dist[0, i] * math.sin(2.0 * math.pi * dist[1, 1] * t + dist[1, 2])
        rhs[i] = spring - bias[i] - phi
        ds[i] = dq[i]
        ds[2 * n + i] = s[3 * n + i]
        ds[3 * n + i] = (u_out[i] - drive[2, i] * s[3 * n + i] - r * spring) / drive[1, i]
    ddq = solve_spd(mass, rhs)
    for i in range(n):
        ds[n + i] = ddq[i]


@njit(cache=True)
def _record(k, t, s, u, rkind, rp, table, ref, ts, ss, us, qr, dqr):
    """Store output sample k: time, state, applied torque, q_ref and q_ref'."""
    ts[k] = t
    ss[k] = s
    us[k] = u
    _reference(rkind, rp, table, t, u.size, ref)
    qr[k] = ref[0]
    dqr[k] = ref[1]


@njit(cache=True)
def _loop(s0, dt, steps, every, hold, max_state, noise_table, plant, drive, parts, fparams, zcut, model, share,
          dist_kind, dist, tau_max, rkind, rp, table, ts, ss, us, qr, dqr):
    """Fixed-step RK4 of plant + controller. Returns (samples written, last step, status code, peak):
    status 0 ok, 1 non-finite state, 2 |state| > max_state."""
    n = drive.shape[1]
    m = s0.size
    nx = 4 * n
    s = s0.copy()
    k1 = np.empty(m)
    k2 = np.empty(m)
    k3 = np.empty(m)
    k4 = np.empty(m)
    tmp = np.empty(m)
    u = np.empty(n)
    u_scratch = np.empty(n)
    u_held = np.zeros(n)
    dz_held = np.zeros(m - nx)
    ref = np.empty((5, n))
    half = 0.5 * dt
    k_out = 0
    status = 0
    peak = 0.0
    noise = noise_table[0]
    k = 0
    for k in range(steps + 1):
        t = k * dt
        if hold > 0:
            if k % hold == 0:
                noise = noise_table[(k // hold) % noise_table.shape[0]]
                _rhs(t, s, u_held, False, noise, plant, drive, parts, fparams, zcut, model, share,
                     dist_kind, dist, tau_max, rkind, rp, table, ref, u_held, k1)
                for i in range(m - nx):
                    dz_held[i] = k1[nx + i]
        else:
            noise = noise_table[k % noise_table.shape[0]]
        use_given = hold > 0
        _rhs(t, s, u_held, use_given, noise, plant, drive, parts, fparams, zcut, model, share, dist_kind, dist,
             tau_max, rkind, rp, table, ref, u, k1)
        if use_given:
            for i in range(m - nx):
                k1[nx + i] = dz_held[i]
        if k % every == 0:
            _record(k_out, t, s, u, rkind, rp, table, ref, ts, ss, us, qr, dqr)
            k_out += 1
        if k == steps:
            break
        for stage in range(3):
            kin = k1 if stage == 0 else (k2 if stage == 1 else k3)
            kout = k2 if stage == 0 else (k3 if stage == 1 else k4)
            h = half if stage < 2 else dt
            for i in range(m):
                tmp[i] = s[i] + h * kin[i]
            _rhs(t + h, tmp, u_held, use_given, noise, plant, drive, parts, fparams, zcut, model, share, dist_kind,
                 dist, tau_max, rkind, rp, table, ref, u_scratch, kout)
            if use_given:
                for i in range(m - nx):
                    kout[nx + i] = dz_held[i]
        bad = 0
        top = 0.0
        for i in range(m):
            v = s[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            tmp[i] = v
            if not math.isfinite(v):
                bad = 1
            elif i < nx and abs(v) > top:
                top = abs(v)
        if bad == 0 and top > max_state:
            bad = 2
        if bad:
            status = bad
            peak = top
            if k % every != 0:
                _record(k_out, t, s, u, rkind, rp, table, ref, ts, ss, us, qr, dqr)
                k_out += 1
            break
        s[:] = tmp
    return k_out, k, status, peak


def _arrays(rigid) -> tuple:
    return (np.ascontiguousarray(rigid._dh_static), np.ascontiguousarray(rigid._offset), np.ascontiguousarray(rigid._mass),
            np.ascontiguousarray(rigid._com), np.ascontiguousarray(rigid._inertia), np.ascontiguousarray(rigid.gravity))


def _parts(controller) -> list:
    from .control.base import Sum

    return list(controller.parts) if isinstance(controller, Sum) else [controller]


def plan(arm, controller, reference, disturbance) -> dict | None:
    """The compiled form of a run's pieces, or None if some piece has none (Python loop)."""
    from .conditions import Disturbance
    from .control.compensator import FlexibilityCompensator
    from .control.decentralized import DecentralizedAdaptiveFuzzy
    from .control.exact_linearization import ExactLinearization
    from .control.feedback_linearization import FeedbackLinearization
    from .control.pd_gravity import PDGravity
    from .control.singular_perturbation import CompositeSingularPerturbation
    from .kernels import mass_and_bias as fast_terms
    from .reference import Sinusoid, _RestToRest

    n = arm.n
    width = max(n, 4)
    parts = _parts(controller)
    codes, fparams, cuts = [], [], [0]
    model = None
    for part in parts:
        fp = np.zeros((6, width))
        kind = type(part)
        if kind in (FeedbackLinearization, CompositeSingularPerturbation, ExactLinearization, PDGravity):
            if getattr(part, "terms", fast_terms) is not fast_terms:
                return None
            if model is not None and model is not part.model.rigid:
                return None
            model = part.model.rigid
            d = part.model.drive
            if kind is ExactLinearization:
                fp[0, :n], fp[1, :n], fp[2, :n], fp[3, :n] = d.r, d.J, d.B, d.K
                fp[4, :4] = part.gains
                codes.append(EFL)
            elif kind is PDGravity:
                fp[0, :n], fp[1, :n], fp[2, :n], fp[3, :n], fp[4, :n], fp[5, :n] = part.kp, part.kd, d.r, d.J, d.B, d.K
                codes.append(PDFF if part.tracking else PD)
            else:
                fp[0, :n], fp[1, :n], fp[2, :n], fp[3, :n], fp[4, :n] = part.kp, part.kd, d.r, d.J, d.B
                if kind is CompositeSingularPerturbation:
                    fp[5, :n] = part.kv
                codes.append(SP if kind is CompositeSingularPerturbation else FL)
        elif type(part) in (FlexibilityCompensator, DecentralizedAdaptiveFuzzy):
            fz = part.fuzzy
            if fz.engine != "fast":
                return None
            comp = type(part) is FlexibilityCompensator
            fp[0, :n] = part.gamma if comp else part.alpha
            if comp:
                fp[2, :n] = part.r
            fp[3, :3] = fz.scale1, fz.scale2, fz.sigma
            fp[4, :2] = part.p[0, 1], part.p[1, 1]
            fp[5, :2] = part.leakage, part.bound
            codes.append(COMPENSATOR if comp else DAFC)
        else:
            return None
        fparams.append(fp)
        cuts.append(cuts[-1] + part.state_size)
    if isinstance(reference, _RestToRest):
        rkind, rp = 0, np.zeros((4, n))
        rp[0], rp[1], rp[2] = reference.q0, reference.q1 - reference.q0, reference.duration
        table = np.zeros((5, 8))
        for k, row in enumerate(reference._TABLE):
            table[k, :len(row)] = row
    elif isinstance(reference, Sinusoid):
        rkind, rp = 1, np.zeros((4, n))
        rp[0], rp[1], rp[2], rp[3] = reference.offset, reference.amplitude, reference.phase, 2.0 * np.pi * reference.frequency
        table = np.zeros((5, 8))
    else:
        return None
    if np.size(rp[0]) != n:
        return None
    dist = np.zeros((2, width))
    dist_kind = NO_DIST
    if disturbance is not None:
        if not isinstance(disturbance, Disturbance):
            return None
        dist_kind = {"constant": CONST_DIST, "step": STEP_DIST, "sine": SINE_DIST}[disturbance.kind]
        dist[0, :n] = disturbance.amplitude
        dist[1, :3] = disturbance.start, disturbance.frequency, disturbance.phase
    plant_rigid = arm.rigid
    d = arm.drive
    return {
        "plant": _arrays(plant_rigid), "drive": np.ascontiguousarray(np.array([d.r, d.J, d.B, d.K])),
        "parts": np.array(codes, dtype=np.int64), "fparams": np.ascontiguousarray(np.array(fparams)),
        "zcut": np.array(cuts, dtype=np.int64), "model": _arrays(model if model is not None else plant_rigid),
        "share": model is None or model is plant_rigid, "dist_kind": dist_kind, "dist": dist,
        "rkind": rkind, "rp": rp, "table": table,
    }


def run_fused(compiled: dict, s0, dt, steps, every, hold, max_state, noise, tau_max, n):
    """Run :func:`_loop`; returns (t, s, tau, q_ref, dq_ref, last step, status code, peak)."""
    n_out = steps // every + 1
    m = s0.size
    ts, ss, us = np.empty(n_out), np.empty((n_out, m)), np.empty((n_out, n))
    qr, dqr = np.empty((n_out, n)), np.empty((n_out, n))
    if noise is None:
        table = np.zeros((1, 4 * n))
    else:
        count = (steps // hold + 1) if hold > 0 else steps + 1
        table = np.array([noise.sample(k) for k in range(count)]).reshape(count, 4 * n)
    limit = np.full(n, np.inf) if tau_max is None else np.asarray(tau_max, dtype=float)
    c = compiled
    k_out, k, status, peak = _loop(np.ascontiguousarray(s0, dtype=float), dt, steps, every, hold, max_state, table,
                                   c["plant"], c["drive"], c["parts"], c["fparams"], c["zcut"], c["model"], c["share"] and noise is None,
                                   c["dist_kind"], c["dist"], limit, c["rkind"], c["rp"], c["table"], ts, ss, us, qr, dqr)
    return ts[:k_out], ss[:k_out], us[:k_out], qr[:k_out], dqr[:k_out], k, status, peak
