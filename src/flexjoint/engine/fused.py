"""The compiled closed loop's engine parts: the RK4 loop, the output recorder and the batch
driver, and the drivers that run a plan through per-structure generated code.

The laws are not here. Each controller part, reference kind, disturbance kind, saturation,
noise and the plant define their equations once (docs/architecture.md);
:mod:`flexjoint.engine.specialised` traces them into a module per structure, with its own ``_rhs``
(the right-hand side) and ``_ref_out`` (q_ref and q_ref' for the recorder), and copies the
templates below into it, where they become numba-compiled functions. So every structure steps,
records and stops alike, whatever code computes its right-hand side: general code (compiled
Newton-Euler kernels) or specialised code (closed-form dynamics, and SIMD lanes for batches).

A run is data: the plan's parameter array ``pf`` (its layout is :class:`flexjoint.engine.specialised.layout.Layout`),
the state and the grid. Few array arguments keep each call cheap (every array passed costs
reference counting), and nothing is allocated per step except by laws that use Taylor-mode
dynamics (exact linearisation, PD with exact feedforward).
"""

from __future__ import annotations

from ..util import numba_cache as _numba_cache  # noqa: F401  (before any flexjoint njit: the safe cache)

# isort: split
import math

import numpy as np
from numba import carray, njit, prange, types
from numba.extending import intrinsic

#: Set in each generated module (the templates below read them): joints, the plant's share of
#: the state (4n, or 5n with motor currents), workspace size, offset of the recorder's reference
#: output in the workspace.
N = NX = WSIZE = W_REF = W_CUR = W_SPRING = 0
ELECTRIC = False


def _rhs(t, s, u_given, use_given, noise, row, pf, w, u_out, ds):  # pragma: no cover - generated per structure
    """Plant state derivative (eq. 4-5) into ds[:NX] and, unless ``use_given`` (sampled control:
    u_given is held), the controller's input (torque, or voltage) into u_out (saturated) and its
    dz into ds[NX:]. The controller measures s[:4n] + noise[row] (and the currents exactly)."""
    raise NotImplementedError("generated per structure by flexjoint.engine.specialised")


def _ref_out(t, pf, w):  # pragma: no cover - generated per structure
    """q_ref(t) and q_ref'(t) into w[W_REF:W_REF + 2n]."""
    raise NotImplementedError("generated per structure by flexjoint.engine.specialised")


def _cur_out(s, u, pf, w):  # pragma: no cover - generated per structure
    """An electric drive's motor currents at state s and applied voltage u into w[W_CUR:W_CUR + n]."""
    raise NotImplementedError("generated per structure by flexjoint.engine.specialised")


def _spring_out(s, pf, w):  # pragma: no cover - generated per structure
    """The link-side joint torques K (r theta - q) at state s into w[W_SPRING:W_SPRING + n]."""
    raise NotImplementedError("generated per structure by flexjoint.engine.specialised")


#: Layout of the running metrics ``acc`` of :func:`_loop`: trapezoid of sum_j e_j^2, first
#: sample time, previous sample time, previous sum_j e_j^2; then per joint (blocks of n) the
#: trapezoid of e_j^2, max |e_j|, max |u_j| (torque, or voltage), the previous e_j^2, for an
#: electric drive max |i_j|, the trapezoid of v_j i_j and the previous v_j i_j, then the
#: trapezoid of u_j^2 and the previous u_j^2, and for an electric drive the trapezoid of i_j^2 and
#: the previous i_j^2, and last max |K_j (r_j theta_j - q_j)| (the link-side joint torque).
ACC_TRAP, ACC_T0, ACC_TPREV, ACC_E2PREV, ACC_HEAD = 0, 1, 2, 3, 4
ACC_PER_JOINT = 12
#: The per-joint blocks of ``acc`` (offsets from ACC_HEAD, in units of n).
ACC_E2, ACC_MAX_E, ACC_MAX_U, ACC_E2_PREV, ACC_MAX_I, ACC_VI, ACC_VI_PREV, ACC_U2, ACC_U2_PREV, ACC_I2, \
    ACC_I2_PREV, ACC_MAX_JOINT = range(ACC_PER_JOINT)


def acc_size(n: int) -> int:
    """Length of the running metrics of an n-joint run."""
    return ACC_HEAD + ACC_PER_JOINT * n


#: The templates copied into every generated module (then compiled there), in order.
TEMPLATES = ("_record", "_loop", "_batch", "_playback")


def _record(k, t, s, u, keep, pf, w, ts, ss, us, qr, dqr, acc):
    """Output sample k: accumulate the metrics of eq. (64) (trapezoid over the output samples,
    as :func:`flexjoint.results.metrics.summary`) into acc and, if ``keep``, store time, state, applied
    torque, q_ref and q_ref'."""
    n = u.size
    ro = W_REF
    _ref_out(t, pf, w)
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
    _spring_out(s, pf, w)
    for j in range(n):
        acc[h + 11 * n + j] = max(acc[h + 11 * n + j], abs(w[W_SPRING + j]))
        e = w[ro + j] - s[j]
        e2 += e * e
        if k > 0:
            acc[h + j] += 0.5 * (acc[h + 3 * n + j] + e * e) * dt
        acc[h + 3 * n + j] = e * e
        acc[h + n + j] = max(acc[h + n + j], abs(e))
        acc[h + 2 * n + j] = max(acc[h + 2 * n + j], abs(u[j]))
        if k > 0:
            acc[h + 7 * n + j] += 0.5 * (acc[h + 8 * n + j] + u[j] * u[j]) * dt
        acc[h + 8 * n + j] = u[j] * u[j]
    if ELECTRIC:
        _cur_out(s, u, pf, w)
        for j in range(n):
            i = w[W_CUR + j]
            power = u[j] * i
            acc[h + 4 * n + j] = max(acc[h + 4 * n + j], abs(i))
            if k > 0:
                acc[h + 5 * n + j] += 0.5 * (acc[h + 6 * n + j] + power) * dt
                acc[h + 9 * n + j] += 0.5 * (acc[h + 10 * n + j] + i * i) * dt
            acc[h + 6 * n + j] = power
            acc[h + 10 * n + j] = i * i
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


def _loop(s0, dt, steps, every, hold, max_state, noise, pf, keep, ts, ss, us, qr, dqr, acc):
    """Fixed-step RK4 of plant + controller. Returns (samples written, last step, status code,
    peak): status 0 ok, 1 non-finite state, 2 |state| > max_state. Output samples go to ts, ss,
    us, qr, dqr if ``keep``; the running metrics (4 + 4n, see ``ACC_*``) to acc always."""
    n = N
    m = s0.size
    nx = NX
    w_own = np.zeros(WSIZE)
    s_own = s0.copy()
    buf = np.zeros((8, m))  # k1 .. k4, tmp, u, u_scratch, u_held (u's use the first n entries)
    dz_own = np.zeros(m - nx)
    w, s, rk, dz_held = _unmanaged(w_own), _unmanaged(s_own), _unmanaged(buf), _unmanaged(dz_own)
    pf, noise, acc = _unmanaged(pf), _unmanaged(noise), _unmanaged(acc)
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
                _rhs(t, s, u_held, False, noise, row, pf, w, u_held, k1)
                for i in range(m - nx):
                    dz_held[i] = k1[nx + i]
        else:
            row = k % rows
        use_given = hold > 0
        _rhs(t, s, u_held, use_given, noise, row, pf, w, u, k1)
        if use_given:
            for i in range(m - nx):
                k1[nx + i] = dz_held[i]
        if k % every == 0:
            _record(k_out, t, s, u, keep, pf, w, ts, ss, us, qr, dqr, acc)
            k_out += 1
        if k == steps:
            break
        for stage in range(3):
            kin = k1 if stage == 0 else (k2 if stage == 1 else k3)
            kout = k2 if stage == 0 else (k3 if stage == 1 else k4)
            h = half if stage < 2 else dt
            for i in range(m):
                tmp[i] = s[i] + h * kin[i]
            _rhs(t + h, tmp, u_held, use_given, noise, row, pf, w, u_scratch, kout)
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
                _record(k_out, t, s, u, keep, pf, w, ts, ss, us, qr, dqr, acc)
                k_out += 1
            break
        s[:] = tmp
    _keep_alive(w_own, s_own, buf, dz_own)
    return k_out, k, status, peak


def _batch(s0s, dt, steps, every, hold, max_state, noise, pfs, accs, ends):
    """Runs b = 0 .. B-1 of one structure, each with its own parameters pfs[b]
    and initial state s0s[b], in parallel threads, keeping only the running metrics accs[b].
    ends[b] = (samples, last step, status code, peak) of :func:`_loop`."""
    n = N
    m = s0s.shape[1]
    for b in prange(s0s.shape[0]):
        k_out, k, status, peak = _loop(s0s[b], dt, steps, every, hold, max_state, noise, pfs[b], False,
                                       np.empty(0), np.empty((0, m)), np.empty((0, n)), np.empty((0, n)),
                                       np.empty((0, n)), accs[b])
        ends[b, 0], ends[b, 1], ends[b, 2], ends[b, 3] = k_out, k, status, peak




def _playback(s0s, starts, dt, sub, samples, u_table, linear, max_state, pfs, cols, out, ends):
    """Open-loop runs b = 0 .. B-1 of the plant alone under a given input, in parallel threads.

    Row b starts from plant state s0s[b] at sample starts[b] of ``u_table`` (one row of inputs
    per sample, samples ``sub * dt`` apart) and runs ``samples`` samples, ``sub`` RK4 steps of
    ``dt`` between two; between samples the input is linear in time (``linear``) or held. The
    state entries ``cols`` at every sample go to out[b, k]; ends[b] = (samples written, status
    code of :func:`_loop`)."""
    n = N
    nx = NX
    for b in prange(s0s.shape[0]):
        w_own = np.zeros(WSIZE)
        s_own = s0s[b].copy()
        buf = np.zeros((9, nx))  # k1 .. k4, tmp, u given, u out (u's use the first n entries)
        noise_own = np.zeros((1, 4 * n))
        w, s, rk, noise = _unmanaged(w_own), _unmanaged(s_own), _unmanaged(buf), _unmanaged(noise_own)
        pf = _unmanaged(pfs[b])
        k1, k2, k3, k4, tmp = rk[0], rk[1], rk[2], rk[3], rk[4]
        u_given, u_out = rk[5, :n], rk[6, :n]
        status = 0
        written = 0
        for k in range(samples):
            for c in range(cols.size):
                out[b, k, c] = s[cols[c]]
            written = k + 1
            if k == samples - 1:
                break
            row = starts[b] + k
            for j in range(sub):
                t = (row * sub + j) * dt
                for stage in range(4):
                    frac = (j + (0.0 if stage == 0 else (0.5 if stage < 3 else 1.0))) / sub
                    for i in range(n):
                        u_given[i] = u_table[row, i]
                        if linear:
                            u_given[i] += frac * (u_table[row + 1, i] - u_table[row, i])
                    if stage == 0:
                        _rhs(t, s, u_given, True, noise, 0, pf, w, u_out, k1)
                    else:
                        kin = k1 if stage == 1 else (k2 if stage == 2 else k3)
                        kout = k2 if stage == 1 else (k3 if stage == 2 else k4)
                        h = 0.5 * dt if stage < 3 else dt
                        for i in range(nx):
                            tmp[i] = s[i] + h * kin[i]
                        _rhs(t + h, tmp, u_given, True, noise, 0, pf, w, u_out, kout)
                top = 0.0
                for i in range(nx):
                    v = s[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                    s[i] = v
                    if not math.isfinite(v):
                        status = 1
                    elif abs(v) > top:
                        top = abs(v)
                if status == 0 and top > max_state:
                    status = 2
                if status:
                    break
            if status:
                break
        ends[b, 0], ends[b, 1] = written, status
        _keep_alive(w_own, s_own, buf, noise_own)
