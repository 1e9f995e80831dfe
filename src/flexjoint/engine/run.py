"""Running plans through their generated code: one run with its time series
(:func:`run_single`), many runs of one structure keeping only their metrics
(:func:`run_batch`), or the plant alone played back under given inputs (:func:`run_playback`)."""

from __future__ import annotations

import numpy as np

from . import specialised
from .fused import acc_size
from .specialised import Plan


def _noise_table(noise, steps: int, hold: int, n: int) -> np.ndarray:
    if noise is None:
        return np.zeros((1, 4 * n))
    count = (steps // hold + 1) if hold > 0 else steps + 1
    return np.array([noise.sample(k) for k in range(count)]).reshape(count, 4 * n)


def _lanes(module, choice: str) -> bool:
    # C runs every batch in lanes, numba those of specialised code; in lanes whatever the group's
    # size (a short group repeats a run), so a row does not depend on how a sweep was cut into chunks
    return hasattr(module, "_batch_lanes") and (choice == "specialised" or not hasattr(module, "_batch"))


def _call(p: Plan, pf: np.ndarray, run):
    """``run(module, variant)`` on the code of plan ``p`` (:func:`specialised.code`); returns
    (its result, module, variant), or None if no code could be generated (an unwritable cache).
    C that fails to compile is reported once and its structure runs on numba instead."""
    from .specialised.cmodule import CompileError

    while True:
        module, choice, key = specialised.code(p, pf)
        if module is None:
            return None
        try:
            return run(module, choice), module, choice
        except CompileError as exc:
            import warnings

            warnings.warn(f"flexjoint: {exc}; this structure runs on numba instead (FLEXJOINT_BACKEND=numba "
                          "avoids the C compiler)", RuntimeWarning, stacklevel=3)
            specialised.discard(key)


def run_single(p: Plan, s0, dt, steps, every, hold, max_state, noise, tau_max):
    """Run plan ``p`` once; returns (t, s, tau, q_ref, dq_ref, last step, status code, peak,
    "specialised" or "general"), or None if no code could be generated (an unwritable cache)."""
    n = p.n
    pf = specialised.with_tau_max(p, tau_max)
    n_out = steps // every + 1
    m = s0.size
    ts, ss, us = np.empty(n_out), np.empty((n_out, m)), np.empty((n_out, n))
    qr, dqr = np.empty((n_out, n)), np.empty((n_out, n))
    table = _noise_table(noise, steps, hold, n)
    s0 = np.ascontiguousarray(s0, dtype=float)

    def run(module, choice):
        loop = specialised.compiled(module, "_loop", "the closed loop")
        return loop(s0, dt, steps, every, hold, max_state, table, module.extend(pf), True, ts, ss, us, qr, dqr,
                    np.zeros(acc_size(n)))

    out = _call(p, pf, run)
    if out is None:
        return None
    (k_out, k, status, peak), _, choice = out
    return ts[:k_out], ss[:k_out], us[:k_out], qr[:k_out], dqr[:k_out], k, status, peak, choice


def run_batch(plans: list[Plan], pfs: np.ndarray, s0s, dt, steps, every, hold, max_state):
    """Runs of one structure (``plans`` share :meth:`Plan.identity`; rows ``pfs`` their
    parameters with torque limits set), in parallel threads or SIMD lanes; returns (accs (B,
    4 + 4n), ends (B, 4), per row the code that ran: "general" or "specialised", with "-lanes"
    where it ran in SIMD lanes)."""
    n = plans[0].n
    s0s = np.ascontiguousarray(s0s, dtype=float)
    pfs = np.ascontiguousarray(pfs, dtype=float)
    accs = np.zeros((s0s.shape[0], acc_size(n)))
    ends = np.zeros((s0s.shape[0], 4))
    codes = ["general"] * s0s.shape[0]
    groups: dict = {}
    for b in range(s0s.shape[0]):
        groups.setdefault(specialised.code_key(plans[b], pfs[b]), []).append(b)
    for rows in groups.values():
        acc, end = accs[rows], ends[rows]

        def run(module, choice):
            extended = module.extend(pfs[rows])
            if _lanes(module, choice):
                lanes = specialised.compiled(module, "_batch_lanes", "the batch in SIMD lanes")
                lanes(s0s[rows], dt, steps, every, hold, max_state, extended, acc, end)
                return choice + "-lanes"
            batch = specialised.compiled(module, "_batch", "the batch")
            batch(s0s[rows], dt, steps, every, hold, max_state, np.zeros((1, 4 * n)), extended, acc, end)
            return choice

        out = _call(plans[rows[0]], pfs[rows[0]], run)
        if out is None:
            raise RuntimeError("no compiled code could be generated (see the warning above)")
        for b in rows:
            codes[b] = out[0]
        accs[rows], ends[rows] = acc, end
    return accs, ends, codes


def run_playback(p: Plan, pfs: np.ndarray, s0s, starts, dt: float, sub: int, samples: int, u_table,
                 linear: bool, cols, max_state: float):
    """Open-loop runs of plan ``p``'s plant (its controller is not called) under the inputs
    ``u_table`` (samples x n, ``sub * dt`` apart), in parallel threads: row b from plant state
    s0s[b] at sample starts[b], with its parameters pfs[b] (:meth:`Plan.pf` layout), for
    ``samples`` samples. Returns (states (B, samples, len(cols)) of the entries ``cols`` at
    every sample, ends (B, 2) = samples written and status code, "specialised" or "general")."""
    pfs = np.ascontiguousarray(np.atleast_2d(pfs), dtype=float)
    s0s = np.ascontiguousarray(np.atleast_2d(s0s), dtype=float)
    starts = np.ascontiguousarray(starts, dtype=np.int64)
    if starts.size and (starts.min() < 0 or starts.max() + samples > len(u_table)):
        raise ValueError(f"rows run past the input table ({len(u_table)} samples)")
    cols = np.ascontiguousarray(cols, dtype=np.int64)
    u_table = np.ascontiguousarray(u_table, dtype=float)
    out = np.full((s0s.shape[0], samples, cols.size), np.nan)
    ends = np.zeros((s0s.shape[0], 2), dtype=np.int64)

    def run(module, choice):
        playback = specialised.compiled(module, "_playback", "the open-loop playback")
        playback(s0s, starts, float(dt), int(sub), int(samples), u_table, bool(linear), float(max_state),
                 module.extend(pfs), cols, out, ends)

    done = _call(p, pfs[0], run)
    if done is None:
        raise RuntimeError("no compiled code could be generated (see the warning above)")
    return out, ends, done[2]
