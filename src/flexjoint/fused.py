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
NumPy reference to 1e-9. :func:`run_batch` runs many parameter sets of one structure in parallel
threads, keeping only the running metrics.

A run is data: :func:`plan` packs every parameter into one float array ``pf`` and the layout
(sizes, part codes, offsets into ``pf``) into one integer array ``pi``; the loop works in one
float workspace ``w`` (:func:`_wlayout`). Few array arguments keep each call cheap (every array
passed costs reference counting), and nothing is allocated per step except by the two baselines
that use Taylor-mode dynamics (exact linearisation, PD with exact feedforward). About 4 us per
RK4 step on paper-sim1 (benchmarks/RESULTS.md).

:func:`run_fused` and :func:`run_batch` hand a long enough run whose structure has specialised
code (:mod:`flexjoint.specialised`: closed-form dynamics, unrolled, SIMD over a batch's runs) to
that code instead; it reuses :func:`_loop` and :func:`_batch` verbatim around its own
right-hand side.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, njit, prange, types
from numba.extending import intrinsic

from .jets import rnea_jet_kernel
from .kernels import _mu_p, mass_bias_flat, solve_flat, solve_spd, workspace_size

# controller part codes
FL, COMPENSATOR, DAFC, SP, PD, PDFF, EFL = 1, 2, 3, 4, 5, 6, 7
# disturbance codes
NO_DIST, CONST_DIST, STEP_DIST, SINE_DIST = 0, 1, 2, 3
# header of the integer layout array ``pi``: sizes, codes and offsets into ``pf``
I_N, I_NPARTS, I_RKIND, I_DIST, I_SHARE, I_PLANT, I_MODEL, I_DRIVE, I_TAUMAX, I_DISTP, I_REF, I_TABLE, I_FP, \
    I_WIDTH, I_PARTS = range(15)


@njit(cache=True, error_model="numpy")
def _wlayout(n):
    """Offsets into the float workspace ``w``: dynamics scratch, plant D and h, controller-model
    D and h, Cholesky scratch, measured state y, v, the plant's right-hand side, a zero vector,
    q_ref and its derivatives (5 n), and the total size."""
    m = workspace_size(n)
    h = m + n * n
    mc = h + n
    hc = mc + n * n
    low = hc + n
    y = low + n * n
    v = y + 4 * n
    rhs = v + n
    zero = rhs + n
    ref = zero + n
    return m, h, mc, hc, low, y, v, rhs, zero, ref, ref + 5 * n


@njit(cache=True, error_model="numpy")
def _reference(pf, pi, t, n, w, ro):
    """q_ref and its derivatives to order 4 into w[ro:ro + 5n] (row k = k-th derivative).
    Kind 0: rest-to-rest (q0, delta (n each), T); kind 1: sine (offset, amplitude, phase, omega)."""
    rp = pi[I_REF]
    if pi[I_RKIND] == 0:
        big_t = pf[rp + 2 * n]
        s = min(max(t, 0.0), big_t) / big_t
        inside = 0.0 <= t <= big_t
        tk = 1.0
        for k in range(5):
            c = 0.0
            if k == 0 or inside:
                tb = pi[I_TABLE] + 8 * k
                for j in range(7, -1, -1):
                    c = c * s + pf[tb + j]
                c = c / tk
            tk *= big_t
            for i in range(n):
                w[ro + k * n + i] = (pf[rp + i] if k == 0 else 0.0) + pf[rp + n + i] * c
    else:
        om = pf[rp + 3 * n]
        for i in range(n):
            arg = om * t + pf[rp + 2 * n + i]
            sn, cs = math.sin(arg), math.cos(arg)
            amp = pf[rp + n + i]
            w[ro + i] = amp * sn + pf[rp + i]
            w[ro + n + i] = amp * om * cs
            w[ro + 2 * n + i] = amp * om**2 * -sn
            w[ro + 3 * n + i] = amp * om**3 * -cs
            w[ro + 4 * n + i] = amp * om**4 * sn


@njit(cache=True, error_model="numpy")
def _arm_arrays(pf, a, n):
    """Array views of an arm block, for the Taylor-mode kernel of :mod:`flexjoint.jets`."""
    return (pf[a:a + 16 * n].reshape((n, 4, 4)), pf[a + 16 * n:a + 17 * n], pf[a + 17 * n:a + 18 * n],
            pf[a + 18 * n:a + 21 * n].reshape((n, 3)), pf[a + 21 * n:a + 30 * n].reshape((n, 3, 3)),
            pf[a + 30 * n:a + 30 * n + 3])


@njit(cache=True, error_model="numpy")
def _fp(pf, pi, p):
    width = pi[I_WIDTH]
    lo = pi[I_FP] + 6 * width * p
    return pf[lo:lo + 6 * width].reshape((6, width))


@njit(cache=True, error_model="numpy")
def _exact_linearization(pf, pi, p, w, mo, ho, u):
    """Spong's exact linearisation (see :mod:`flexjoint.control.exact_linearization`)."""
    n = pi[I_N]
    fp = _fp(pf, pi, p)
    model = _arm_arrays(pf, pi[I_MODEL], n)
    lay = _wlayout(n)
    mass = w[mo:mo + n * n].reshape((n, n))
    bias = w[ho:ho + n]
    y = lay[5]
    q, dq, th, dth = w[y:y + n], w[y + n:y + 2 * n], w[y + 2 * n:y + 3 * n], w[y + 3 * n:y + 4 * n]
    ref = w[lay[9]:lay[9] + 5 * n].reshape((5, n))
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
    ddphi = ddq + (mass @ v + a2) / big_k
    add = big_j / r * ddphi + big_b / r * dphi + r * big_k * (phi - q)
    for i in range(n):
        u[i] += add[i]


@njit(cache=True, error_model="numpy")
def _pd_gravity(pf, pi, p, tracking, w, u):
    """Tomei's PD with gravity compensation, regulation or tracking form (see
    :mod:`flexjoint.control.pd_gravity`)."""
    n = pi[I_N]
    fb = pi[I_FP] + 6 * pi[I_WIDTH] * p
    wd = pi[I_WIDTH]
    _, _, _, mc, hc, _, y, _, _, zero, ro, _ = (0,) + _wlayout(n)
    if not tracking:
        for i in range(n):
            w[zero + i] = 0.0
        mass_bias_flat(pf, pi[I_MODEL], n, w, ro, zero, w, 0, mc, hc)
        for i in range(n):
            kp, kd, r, big_k = pf[fb + i], pf[fb + wd + i], pf[fb + 2 * wd + i], pf[fb + 5 * wd + i]
            g = w[hc + i]
            u[i] += r * (kp * (w[ro + i] + g / big_k - r * w[y + 2 * n + i]) - kd * r * w[y + 3 * n + i] + g)
        return
    fp = _fp(pf, pi, p)
    model = _arm_arrays(pf, pi[I_MODEL], n)
    ref = w[ro:ro + 5 * n].reshape((5, n))
    kp, kd, r, big_j, big_b, big_k = fp[0, :n], fp[1, :n], fp[2, :n], fp[3, :n], fp[4, :n], fp[5, :n]
    phi = r * w[y + 2 * n:y + 3 * n]
    dphi = r * w[y + 3 * n:y + 4 * n]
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


@njit(cache=True, error_model="numpy")
def _fuzzy_joint(z, zo, x1, x2, scale1, scale2, two_s2, xp2, sign, leakage, bound, dz):
    """One joint of eq. (24)-(25) with weights z[zo:zo + 9]: returns w^T psi and writes
    sign * xp2 psi (robust-modified; law (35) with sign -1, (55) with sign +1) to dz[zo:zo + 9]."""
    a = x1 / scale1
    b = x2 / scale2
    ma0, ma1, ma2 = _mu_p(a), math.exp(-a * a / two_s2), _mu_p(-a)
    mb0, mb1, mb2 = _mu_p(b), math.exp(-b * b / two_s2), _mu_p(-b)
    total = (ma0 + ma1 + ma2) * (mb0 + mb1 + mb2)
    out = 0.0
    for i in range(3):
        mi = ma0 if i == 0 else (ma1 if i == 1 else ma2)
        for k in range(3):
            mk = mb0 if k == 0 else (mb1 if k == 1 else mb2)
            psi = mi * mk / total
            out += z[zo + 3 * i + k] * psi
            dz[zo + 3 * i + k] = sign * (xp2 * psi) - leakage * z[zo + 3 * i + k]
    if bound < math.inf:
        norm2 = 0.0
        outward = 0.0
        for l in range(zo, zo + 9):
            norm2 += z[l] * z[l]
            outward += z[l] * dz[l]
        if norm2 >= bound * bound and outward > 0.0:
            for l in range(zo, zo + 9):
                dz[l] -= outward / norm2 * z[l]
    return out


@njit(cache=True, error_model="numpy")
def _control(pf, pi, w, s, ds, u):
    """u (n,) and the adaptive part of ds of the summed controller, from the measured plant state
    in w and the controller state s[4n:]. With ``share``, the plant's D and h (already in w)
    serve the model-based laws."""
    n = pi[I_N]
    nx = 4 * n
    ks, mp, hp, mc, hc, _, y, v, _, _, ro, _ = (0,) + _wlayout(n)
    for i in range(n):
        u[i] = 0.0
    nparts = pi[I_NPARTS]
    wd = pi[I_WIDTH]
    for p in range(nparts):
        code = pi[I_PARTS + p]
        za = nx + pi[I_PARTS + nparts + p]
        fb = pi[I_FP] + 6 * wd * p
        if code == PD or code == PDFF:
            _pd_gravity(pf, pi, p, code == PDFF, w, u)
        elif code == FL or code == SP or code == EFL:
            mo, ho = mp, hp
            if pi[I_SHARE] == 0:
                mo, ho = mc, hc
                mass_bias_flat(pf, pi[I_MODEL], n, w, y, y + n, w, ks, mo, ho)
            if code == EFL:
                _exact_linearization(pf, pi, p, w, mo, ho, u)
                continue
            for i in range(n):
                w[v + i] = (w[ro + 2 * n + i] + pf[fb + wd + i] * (w[ro + n + i] - w[y + n + i])
                            + pf[fb + i] * (w[ro + i] - w[y + i]))
            for i in range(n):
                dv = 0.0
                for k in range(n):
                    dv += w[mo + n * i + k] * w[v + k]
                r = pf[fb + 2 * wd + i]
                ui = r * (dv + w[ho + i]) + pf[fb + 3 * wd + i] / r * w[v + i] + pf[fb + 4 * wd + i] / r * w[y + n + i]
                if code == SP:
                    ui = ui + r * pf[fb + 5 * wd + i] * (w[y + n + i] - r * w[y + 3 * n + i])
                u[i] += ui
        else:
            two_s2 = 2.0 * pf[fb + 3 * wd + 2] ** 2
            comp = code == COMPENSATOR
            for j in range(n):
                if comp:
                    x1 = w[y + 2 * n + j] - w[y + j] / pf[fb + 2 * wd + j]
                    x2 = w[y + 3 * n + j] - w[y + n + j] / pf[fb + 2 * wd + j]
                else:
                    x1 = w[ro + j] - w[y + j]
                    x2 = w[ro + n + j] - w[y + n + j]
                xp2 = pf[fb + j] * (x1 * pf[fb + 4 * wd] + x2 * pf[fb + 4 * wd + 1])
                u[j] += _fuzzy_joint(s, za + 9 * j, x1, x2, pf[fb + 3 * wd], pf[fb + 3 * wd + 1], two_s2, xp2,
                                     -1.0 if comp else 1.0, pf[fb + 5 * wd], pf[fb + 5 * wd + 1], ds)


@njit(cache=True, error_model="numpy")
def _rhs(t, s, u_given, use_given, noise, row, pf, pi, w, u_out, ds):
    """Plant state derivative (eq. 4-5) into ds[:4n] and, unless ``use_given`` (sampled control:
    u_given is held), the controller's torque into u_out (saturated) and its dz into ds[4n:].
    The controller measures s[:4n] + noise[row]."""
    n = pi[I_N]
    ks, mp, hp, _, _, low, y, _, rhs, _, ro, _ = (0,) + _wlayout(n)
    mass_bias_flat(pf, pi[I_PLANT], n, s, 0, n, w, ks, mp, hp)
    if use_given:
        for i in range(n):
            u_out[i] = u_given[i]
    else:
        _reference(pf, pi, t, n, w, ro)
        for i in range(4 * n):
            w[y + i] = s[i] + noise[row, i]
        _control(pf, pi, w, s, ds, u_out)
        tm = pi[I_TAUMAX]
        for i in range(n):
            u_out[i] = min(max(u_out[i], -pf[tm + i]), pf[tm + i])
    dr = pi[I_DRIVE]
    dk = pi[I_DIST]
    dp = pi[I_DISTP]
    for i in range(n):
        r, big_k = pf[dr + i], pf[dr + 3 * n + i]
        spring = big_k * (r * s[2 * n + i] - s[i])
        phi = 0.0
        if dk == CONST_DIST:
            phi = pf[dp + i]
        elif dk == STEP_DIST:
            phi = pf[dp + i] if t >= pf[dp + n] else 0.0
        elif dk == SINE_DIST:
            phi = pf[dp + i] * math.sin(2.0 * math.pi * pf[dp + n + 1] * t + pf[dp + n + 2])
        w[rhs + i] = spring - w[hp + i] - phi
        ds[i] = s[n + i]
        ds[2 * n + i] = s[3 * n + i]
        ds[3 * n + i] = (u_out[i] - pf[dr + 2 * n + i] * s[3 * n + i] - r * spring) / pf[dr + n + i]
    solve_flat(w, mp, rhs, low, n, ds, n)


#: Layout of the running metrics ``acc`` of :func:`_loop`: trapezoid of sum_j e_j^2, first
#: sample time, previous sample time, previous sum_j e_j^2; then per joint the trapezoid of
#: e_j^2, max |e_j|, max |tau_j| and the previous e_j^2.
ACC_TRAP, ACC_T0, ACC_TPREV, ACC_E2PREV, ACC_HEAD = 0, 1, 2, 3, 4


@njit(cache=True, error_model="numpy")
def _record(k, t, s, u, keep, pf, pi, w, ts, ss, us, qr, dqr, acc):
    """Output sample k: accumulate the metrics of eq. (64) (trapezoid over the output samples,
    as :func:`flexjoint.metrics.summary`) into acc and, if ``keep``, store time, state, applied
    torque, q_ref and q_ref'."""
    n = u.size
    ro = _wlayout(n)[9]
    _reference(pf, pi, t, n, w, ro)
    if keep:
        ts[k] = t
        ss[k] = s
        us[k] = u
        for i in range(n):
            qr[k, i] = w[ro + i]
            dqr[k, i] = w[ro + n + i]
    h = ACC_HEAD
    e2 = 0.0
    dt = t - acc[ACC_TPREV]
    for j in range(n):
        e = w[ro + j] - s[j]
        e2 += e * e
        if k > 0:
            acc[h + j] += 0.5 * (acc[h + 3 * n + j] + e * e) * dt
        acc[h + 3 * n + j] = e * e
        acc[h + n + j] = max(acc[h + n + j], abs(e))
        acc[h + 2 * n + j] = max(acc[h + 2 * n + j], abs(u[j]))
    if k == 0:
        acc[ACC_T0] = t
    else:
        acc[ACC_TRAP] += 0.5 * (acc[ACC_E2PREV] + e2) * dt
    acc[ACC_E2PREV] = e2
    acc[ACC_TPREV] = t


@intrinsic
def _address_to_pointer(typingctx, address, like):
    """The C pointer at ``address`` to elements of ``like``'s dtype (for :func:`_unmanaged`)."""
    ptr = types.CPointer(like.dtype)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(ptr))

    return ptr(address, like), codegen


@njit(cache=True, error_model="numpy")
def _unmanaged(a):
    """A view of the C-contiguous array ``a`` that numba does not reference-count.

    Every array a compiled call receives costs an atomic increment and decrement of its
    reference count; in the RK4 loop that is about a fifth of the run time. Views made by
    ``carray`` carry no reference count, so the loop hands those to the right-hand side. They
    are valid while ``a`` is: :func:`_loop` keeps the arrays it allocates alive to its end
    (:func:`_keep_alive`).
    """
    if not a.flags.c_contiguous:
        raise ValueError("the compiled loop needs C-contiguous arrays")
    return carray(_address_to_pointer(a.ctypes.data, a), a.shape)


@njit(cache=True, error_model="numpy")
def _keep_alive(*arrays):
    """Nothing; a use of ``arrays`` that keeps them allocated until this point.

    numba frees an array right after its last use in the function's IR. The loop works on
    :func:`_unmanaged` views of arrays it allocates, so without a later use their memory would
    go back to the allocator before the loop runs (and be handed out again, e.g. to another
    thread of :func:`_batch`, while the loop still writes to it).
    """
    return len(arrays)


@njit(cache=True, error_model="numpy")
def _loop(s0, dt, steps, every, hold, max_state, noise, pf, pi, keep, ts, ss, us, qr, dqr, acc):
    """Fixed-step RK4 of plant + controller. Returns (samples written, last step, status code,
    peak): status 0 ok, 1 non-finite state, 2 |state| > max_state. Output samples go to ts, ss,
    us, qr, dqr if ``keep``; the running metrics (4 + 4n, see ``ACC_*``) to acc always."""
    n = pi[I_N]
    m = s0.size
    nx = 4 * n
    w_own = np.zeros(_wlayout(n)[-1])
    s_own = s0.copy()
    buf = np.zeros((8, m))  # k1 .. k4, tmp, u, u_scratch, u_held (u's use the first n entries)
    dz_own = np.zeros(m - nx)
    w, s, rk, dz_held = _unmanaged(w_own), _unmanaged(s_own), _unmanaged(buf), _unmanaged(dz_own)
    pf, pi, noise, acc = _unmanaged(pf), _unmanaged(pi), _unmanaged(noise), _unmanaged(acc)
    k1, k2, k3, k4, tmp = rk[0], rk[1], rk[2], rk[3], rk[4]
    u, u_scratch, u_held = rk[5, :n], rk[6, :n], rk[7, :n]
    acc[:] = 0.0
    half = 0.5 * dt
    k_out = 0
    status = 0
    peak = 0.0
    rows = noise.shape[0]
    row = 0
    k = 0
    for k in range(steps + 1):
        t = k * dt
        if hold > 0:
            if k % hold == 0:
                row = (k // hold) % rows
                _rhs(t, s, u_held, False, noise, row, pf, pi, w, u_held, k1)
                for i in range(m - nx):
                    dz_held[i] = k1[nx + i]
        else:
            row = k % rows
        use_given = hold > 0
        _rhs(t, s, u_held, use_given, noise, row, pf, pi, w, u, k1)
        if use_given:
            for i in range(m - nx):
                k1[nx + i] = dz_held[i]
        if k % every == 0:
            _record(k_out, t, s, u, keep, pf, pi, w, ts, ss, us, qr, dqr, acc)
            k_out += 1
        if k == steps:
            break
        for stage in range(3):
            kin = k1 if stage == 0 else (k2 if stage == 1 else k3)
            kout = k2 if stage == 0 else (k3 if stage == 1 else k4)
            h = half if stage < 2 else dt
            for i in range(m):
                tmp[i] = s[i] + h * kin[i]
            _rhs(t + h, tmp, u_held, use_given, noise, row, pf, pi, w, u_scratch, kout)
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
                _record(k_out, t, s, u, keep, pf, pi, w, ts, ss, us, qr, dqr, acc)
                k_out += 1
            break
        s[:] = tmp
    _keep_alive(w_own, s_own, buf, dz_own)
    return k_out, k, status, peak


@njit(cache=True, parallel=True, error_model="numpy")
def _batch(s0s, dt, steps, every, hold, max_state, noise, pfs, pi, accs, ends):
    """Runs b = 0 .. B-1 of one compiled structure (``pi``), each with its own parameters pfs[b]
    and initial state s0s[b], in parallel threads, keeping only the running metrics accs[b].
    ends[b] = (samples, last step, status code, peak) of :func:`_loop`."""
    n = pi[I_N]
    m = s0s.shape[1]
    for b in prange(s0s.shape[0]):
        k_out, k, status, peak = _loop(s0s[b], dt, steps, every, hold, max_state, noise, pfs[b], pi, False,
                                       np.empty(0), np.empty((0, m)), np.empty((0, n)), np.empty((0, n)),
                                       np.empty((0, n)), accs[b])
        ends[b, 0], ends[b, 1], ends[b, 2], ends[b, 3] = k_out, k, status, peak


def _specialised(pf, pi, steps):
    """The specialised module for this plan (:mod:`flexjoint.specialised`), or None."""
    from . import specialised

    return specialised.module_for(pf, pi) if specialised.wanted(steps) else None


def run_batch(s0s, dt, steps, every, hold, max_state, pfs, pi) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Run :func:`_batch` (or a specialised module's, for each group of rows it serves); returns
    (accs (B, 4 + 4n), ends (B, 4), per row the code that ran: "general", "specialised" or, for
    groups of at least ``LANES`` rows, "specialised-lanes" (:mod:`flexjoint.specialised.lanes`))."""
    from . import specialised

    n = int(pi[I_N])
    s0s = np.ascontiguousarray(s0s, dtype=float)
    pfs = np.ascontiguousarray(pfs, dtype=float)
    accs = np.zeros((s0s.shape[0], ACC_HEAD + 4 * n))
    ends = np.zeros((s0s.shape[0], 4))
    codes = ["general"] * s0s.shape[0]
    groups: dict = {}
    for b in range(s0s.shape[0]):
        key = specialised.structure(pfs[b], pi) if specialised.wanted(steps) else None
        groups.setdefault(key, []).append(b)
    for key, rows in groups.items():
        module = specialised.module_for(pfs[rows[0]], pi) if key is not None else None
        acc, end = accs[rows], ends[rows]
        if module is None:
            _batch(s0s[rows], dt, steps, every, hold, max_state, np.zeros((1, 4 * n)), pfs[rows], pi, acc, end)
        elif len(rows) >= module.LANES:  # SIMD over runs; a short last group of lanes repeats a run
            module._batch_lanes(s0s[rows], dt, steps, every, hold, max_state, module.extend(pfs[rows]), acc, end)
            for b in rows:
                codes[b] = "specialised-lanes"
        else:
            module._batch(s0s[rows], dt, steps, every, hold, max_state, np.zeros((1, 4 * n)), module.extend(pfs[rows]),
                          pi, acc, end)
            for b in rows:
                codes[b] = "specialised"
        accs[rows], ends[rows] = acc, end
    return accs, ends, codes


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
    from .kernels import pack_arm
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
    dist = np.zeros(n + 3)
    dist_kind = NO_DIST
    if disturbance is not None:
        if not isinstance(disturbance, Disturbance):
            return None
        dist_kind = {"constant": CONST_DIST, "step": STEP_DIST, "sine": SINE_DIST}[disturbance.kind]
        dist[:n] = disturbance.amplitude
        dist[n:] = disturbance.start, disturbance.frequency, disturbance.phase
    d = arm.drive
    blocks = {"plant": pack_arm(arm.rigid), "model": pack_arm(model if model is not None else arm.rigid),
              "drive": np.concatenate([d.r, d.J, d.B, d.K]), "tau_max": np.full(n, np.inf), "dist": dist,
              "ref": rp.ravel(), "table": table.ravel(), "fp": np.array(fparams).ravel()}
    pi = np.zeros(I_PARTS + 2 * len(codes) + 1, dtype=np.int64)
    pi[I_N], pi[I_NPARTS], pi[I_RKIND], pi[I_DIST], pi[I_WIDTH] = n, len(codes), rkind, dist_kind, width
    pi[I_SHARE] = model is None or model is arm.rigid
    pi[I_PARTS:I_PARTS + len(codes)] = codes
    pi[I_PARTS + len(codes):] = cuts
    offset = 0
    for key, slot in (("plant", I_PLANT), ("model", I_MODEL), ("drive", I_DRIVE), ("tau_max", I_TAUMAX),
                      ("dist", I_DISTP), ("ref", I_REF), ("table", I_TABLE), ("fp", I_FP)):
        pi[slot] = offset
        offset += blocks[key].size
    return {"pf": np.concatenate(list(blocks.values())), "pi": pi}


def _noise_table(noise, steps: int, hold: int, n: int) -> np.ndarray:
    if noise is None:
        return np.zeros((1, 4 * n))
    count = (steps // hold + 1) if hold > 0 else steps + 1
    return np.array([noise.sample(k) for k in range(count)]).reshape(count, 4 * n)


def with_conditions(compiled: dict, tau_max, noisy: bool) -> tuple[np.ndarray, np.ndarray]:
    """(pf, pi) of a plan with the torque limits set; a noisy measurement stops the controller
    from reusing the plant's D and h."""
    pf, pi = compiled["pf"].copy(), compiled["pi"].copy()
    n = int(pi[I_N])
    if tau_max is not None:
        pf[pi[I_TAUMAX]:pi[I_TAUMAX] + n] = tau_max
    if noisy:
        pi[I_SHARE] = 0
    return pf, pi


def run_fused(compiled: dict, s0, dt, steps, every, hold, max_state, noise, tau_max, n):
    """Run :func:`_loop`, or the specialised module's (:mod:`flexjoint.specialised`) when there is
    one and the run is long enough; returns (t, s, tau, q_ref, dq_ref, last step, status code,
    peak, "specialised" or "general")."""
    n_out = steps // every + 1
    m = s0.size
    ts, ss, us = np.empty(n_out), np.empty((n_out, m)), np.empty((n_out, n))
    qr, dqr = np.empty((n_out, n)), np.empty((n_out, n))
    pf, pi = with_conditions(compiled, tau_max, noise is not None)
    module = _specialised(pf, pi, steps)
    loop = _loop if module is None else module._loop
    k_out, k, status, peak = loop(np.ascontiguousarray(s0, dtype=float), dt, steps, every, hold, max_state,
                                  _noise_table(noise, steps, hold, n), pf if module is None else module.extend(pf),
                                  pi, True, ts, ss, us, qr, dqr, np.zeros(ACC_HEAD + 4 * n))
    code = "general" if module is None else "specialised"
    return ts[:k_out], ss[:k_out], us[:k_out], qr[:k_out], dqr[:k_out], k, status, peak, code
