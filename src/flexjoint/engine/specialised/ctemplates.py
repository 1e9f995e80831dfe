"""The engine around the traced statements, in C: the RK4 loop, the output recorder and the lane
driver of the compiled code (:mod:`.csource` prints a structure's statements around them).

They are :func:`flexjoint.engine.fused._loop`, :func:`flexjoint.engine.fused._record`, :func:`flexjoint.engine.fused._playback`, and the lane RK4 loop and
batch driver of :mod:`.lanes`, written in C with the same operations in the same order (the numba
forms serve where no C compiler is present; tests/test_ccode.py holds the two to each other, to
the bit). The laws are not here: each is defined once and traced (docs/architecture.md).

Names the generated unit defines before these templates: the sizes ``N``, ``NX``, ``M``,
``EXTENDED``, ``WSIZE``, ``W_REF``, ``W_CUR``, ``W_SPRING``, ``ELECTRIC``, ``NOISE_COLS``; the
recorder's offsets ``ACC_*`` (:mod:`flexjoint.engine.fused`); and the functions ``fj_rhs``,
``fj_ref_out``, ``fj_cur_out``, ``fj_spring_out`` (scalar unit) or ``fj_rhs_lanes``,
``fj_rhs_lanes_given``, ``fj_record_lanes`` and the lane offsets ``SO``, ``DO``, ``GO``,
``UO``, ``GSIZE`` (lane unit).
"""

#: The scalar unit's engine: fj_record and the exported fj_loop and fj_playback.
SCALAR = r"""
static void fj_record(int64_t k, double t, const double *s, const double *u, int64_t keep, const double *pf,
                      double *w, double *ts, double *ss, double *us, double *qr, double *dqr, double *acc)
{
    const int64_t n = N;
    const int64_t h = ACC_HEAD;
    fj_ref_out(t, pf, w);
    if (keep) {
        ts[k] = t;
        for (int64_t i = 0; i < M; i++) ss[k * M + i] = s[i];
        for (int64_t i = 0; i < n; i++) {
            us[k * n + i] = u[i];
            qr[k * n + i] = w[W_REF + i];
            dqr[k * n + i] = w[W_REF + n + i];
        }
    }
    double e2 = 0.0;
    const double dt = t - acc[ACC_TPREV];
    fj_spring_out(s, pf, w);
    for (int64_t j = 0; j < n; j++) {
        double *mj = &acc[h + ACC_MAX_JOINT * n + j];
        *mj = fj_max(*mj, fabs(w[W_SPRING + j]));
        const double e = w[W_REF + j] - s[j];
        e2 += e * e;
        if (k > 0) acc[h + ACC_E2 * n + j] += 0.5 * (acc[h + ACC_E2_PREV * n + j] + e * e) * dt;
        acc[h + ACC_E2_PREV * n + j] = e * e;
        acc[h + ACC_MAX_E * n + j] = fj_max(acc[h + ACC_MAX_E * n + j], fabs(e));
        acc[h + ACC_MAX_U * n + j] = fj_max(acc[h + ACC_MAX_U * n + j], fabs(u[j]));
        if (k > 0) acc[h + ACC_U2 * n + j] += 0.5 * (acc[h + ACC_U2_PREV * n + j] + u[j] * u[j]) * dt;
        acc[h + ACC_U2_PREV * n + j] = u[j] * u[j];
    }
    if (ELECTRIC) {
        fj_cur_out(s, u, pf, w);
        for (int64_t j = 0; j < n; j++) {
            const double i = w[W_CUR + j];
            const double power = u[j] * i;
            acc[h + ACC_MAX_I * n + j] = fj_max(acc[h + ACC_MAX_I * n + j], fabs(i));
            if (k > 0) {
                acc[h + ACC_VI * n + j] += 0.5 * (acc[h + ACC_VI_PREV * n + j] + power) * dt;
                acc[h + ACC_I2 * n + j] += 0.5 * (acc[h + ACC_I2_PREV * n + j] + i * i) * dt;
            }
            acc[h + ACC_VI_PREV * n + j] = power;
            acc[h + ACC_I2_PREV * n + j] = i * i;
        }
    }
    if (k == 0) acc[ACC_T0] = t;
    else acc[ACC_TRAP] += 0.5 * (acc[ACC_E2PREV] + e2) * dt;
    acc[ACC_E2PREV] = e2;
    acc[ACC_TPREV] = t;
}

/* Scratch doubles fj_loop needs. */
int64_t fj_loop_scratch(void) { return WSIZE + M + 8 * M + (M - NX) + 1; }

/* flexjoint.engine.fused._loop: fixed-step RK4 of plant + controller; result = (samples written, last
   step, status code (0 ok, 1 non-finite, 2 |state| > max_state), peak). */
void fj_loop(const double *s0, double dt, int64_t steps, int64_t every, int64_t hold, double max_state,
             const double *noise, int64_t rows, const double *pf, int64_t keep, double *ts, double *ss, double *us,
             double *qr, double *dqr, double *acc, double *scratch, double *result)
{
    const int64_t m = M, nx = NX;
    double *w = scratch, *s = w + WSIZE, *rk = s + M, *dz_held = rk + 8 * M;
    for (int64_t i = 0; i < WSIZE; i++) w[i] = 0.0;
    for (int64_t i = 0; i < m; i++) s[i] = s0[i];
    for (int64_t i = 0; i < 8 * M + (M - NX); i++) rk[i] = 0.0;
    double *k1 = rk, *k2 = rk + M, *k3 = rk + 2 * M, *k4 = rk + 3 * M, *tmp = rk + 4 * M;
    double *u = rk + 5 * M, *u_scratch = rk + 6 * M, *u_held = rk + 7 * M;
    for (int64_t i = 0; i < ACC_SIZE; i++) acc[i] = 0.0;
    const double half = 0.5 * dt;
    int64_t k_out = 0, status = 0, row = 0, k = 0;
    double peak = 0.0;
    for (k = 0; k < steps + 1; k++) {
        const double t = k * dt;
        if (hold > 0) {
            if (k % hold == 0) {
                row = (k / hold) % rows;
                fj_rhs(t, s, u_held, 0, noise, row, pf, w, u_held, k1);
                for (int64_t i = 0; i < m - nx; i++) dz_held[i] = k1[nx + i];
            }
        } else {
            row = k % rows;
        }
        const int use_given = hold > 0;
        fj_rhs(t, s, u_held, use_given, noise, row, pf, w, u, k1);
        if (use_given) for (int64_t i = 0; i < m - nx; i++) k1[nx + i] = dz_held[i];
        if (k % every == 0) {
            fj_record(k_out, t, s, u, keep, pf, w, ts, ss, us, qr, dqr, acc);
            k_out += 1;
        }
        if (k == steps) break;
        for (int stage = 0; stage < 3; stage++) {
            const double *kin = stage == 0 ? k1 : (stage == 1 ? k2 : k3);
            double *kout = stage == 0 ? k2 : (stage == 1 ? k3 : k4);
            const double h = stage < 2 ? half : dt;
            for (int64_t i = 0; i < m; i++) tmp[i] = s[i] + h * kin[i];
            fj_rhs(t + h, tmp, u_held, use_given, noise, row, pf, w, u_scratch, kout);
            if (use_given) for (int64_t i = 0; i < m - nx; i++) kout[nx + i] = dz_held[i];
        }
        int bad = 0;
        double top = 0.0;
        for (int64_t i = 0; i < m; i++) {
            const double v = s[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            tmp[i] = v;
            if (!isfinite(v)) bad = 1;
            else if (i < nx && fabs(v) > top) top = fabs(v);
        }
        if (bad == 0 && top > max_state) bad = 2;
        if (bad) {
            status = bad;
            peak = top;
            if (k % every != 0) {
                fj_record(k_out, t, s, u, keep, pf, w, ts, ss, us, qr, dqr, acc);
                k_out += 1;
            }
            break;
        }
        for (int64_t i = 0; i < m; i++) s[i] = tmp[i];
    }
    result[0] = (double)k_out;
    result[1] = (double)k;
    result[2] = (double)status;
    result[3] = peak;
}

/* Scratch doubles fj_playback needs (one row at a time). */
int64_t fj_playback_scratch(void) { return WSIZE + M + 9 * M + 4 * N; }

/* flexjoint.engine.fused._playback for rows b0 .. b1 - 1: the plant alone under the inputs
   u_table (one row per sample, sub RK4 steps of dt between two samples, linear in time or held);
   out[b, k, c] = s[cols[c]] at every sample, ends[b] = (samples written, status code). */
void fj_playback(int64_t b0, int64_t b1, const double *s0s, const int64_t *starts, double dt, int64_t sub,
                 int64_t samples, const double *u_table, int64_t linear, double max_state, const double *pfs,
                 const int64_t *cols, int64_t ncols, double *out, int64_t *ends, double *scratch)
{
    const int64_t n = N, nx = NX;
    double *w = scratch, *s = w + WSIZE, *rk = s + M, *noise = rk + 9 * M;
    double *k1 = rk, *k2 = rk + M, *k3 = rk + 2 * M, *k4 = rk + 3 * M, *tmp = rk + 4 * M;
    double *u_given = rk + 5 * M, *u_out = rk + 6 * M;
    for (int64_t b = b0; b < b1; b++) {
        for (int64_t i = 0; i < WSIZE; i++) w[i] = 0.0;
        for (int64_t i = 0; i < M; i++) s[i] = s0s[b * M + i];
        for (int64_t i = 0; i < 9 * M + 4 * N; i++) rk[i] = 0.0;
        const double *pf = pfs + b * EXTENDED;
        int64_t status = 0, written = 0;
        for (int64_t k = 0; k < samples; k++) {
            for (int64_t c = 0; c < ncols; c++) out[(b * samples + k) * ncols + c] = s[cols[c]];
            written = k + 1;
            if (k == samples - 1) break;
            const int64_t row = starts[b] + k;
            for (int64_t j = 0; j < sub; j++) {
                const double t = (double)(row * sub + j) * dt;
                for (int stage = 0; stage < 4; stage++) {
                    const double frac = ((double)j + (stage == 0 ? 0.0 : (stage < 3 ? 0.5 : 1.0))) / (double)sub;
                    for (int64_t i = 0; i < n; i++) {
                        u_given[i] = u_table[row * n + i];
                        if (linear) u_given[i] += frac * (u_table[(row + 1) * n + i] - u_table[row * n + i]);
                    }
                    if (stage == 0) {
                        fj_rhs(t, s, u_given, 1, noise, 0, pf, w, u_out, k1);
                    } else {
                        const double *kin = stage == 1 ? k1 : (stage == 2 ? k2 : k3);
                        double *kout = stage == 1 ? k2 : (stage == 2 ? k3 : k4);
                        const double h = stage < 3 ? 0.5 * dt : dt;
                        for (int64_t i = 0; i < nx; i++) tmp[i] = s[i] + h * kin[i];
                        fj_rhs(t + h, tmp, u_given, 1, noise, 0, pf, w, u_out, kout);
                    }
                }
                double top = 0.0;
                for (int64_t i = 0; i < nx; i++) {
                    const double v = s[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                    s[i] = v;
                    if (!isfinite(v)) status = 1;
                    else if (fabs(v) > top) top = fabs(v);
                }
                if (status == 0 && top > max_state) status = 2;
                if (status) break;
            }
            if (status) break;
        }
        ends[2 * b] = written;
        ends[2 * b + 1] = status;
    }
}
"""

#: The lane unit's engine: the lane RK4 loop of :mod:`.lanes` (``_group``) and the batch driver
#: over a range of groups (the caller's threads take ranges).
LANES = r"""
/* Scratch doubles one thread of fj_batch_lanes needs. */
int64_t fj_lanes_scratch(void)
{
    return GSIZE + M * LANES + 4 * M * LANES + M * LANES + 2 * N * LANES + (M - NX) * LANES + 1
           + 4 * LANES + LANES * ACC_SIZE + 4 * LANES + LANES * M;
}

static void fj_group(const double *S0, double dt, int64_t steps, int64_t every, int64_t hold, double max_state,
                     double *restrict G, double *ACC, double *ENDS, double *scratch)
{
    double *restrict S = scratch, *restrict K = S + M * LANES, *restrict TMP = K + 4 * M * LANES;
    double *U = TMP + M * LANES, *UH = U + N * LANES;
    double *DZH = UH + N * LANES;
    double *alive = DZH + (M - NX) * LANES + 1, *keep_ = alive + LANES;
    int64_t k_out[LANES];
    for (int64_t i = 0; i < N * LANES; i++) { U[i] = 0.0; UH[i] = 0.0; }
    for (int64_t i = 0; i < (M - NX) * LANES + 1; i++) DZH[i] = 0.0;
    for (int l = 0; l < LANES; l++) { alive[l] = 1.0; keep_[l] = 1.0; k_out[l] = 0; }
    for (int l = 0; l < LANES; l++)
        for (int64_t i = 0; i < M; i++) S[i * LANES + l] = S0[l * M + i];
    for (int64_t i = 0; i < LANES * ACC_SIZE; i++) ACC[i] = 0.0;
    const double half = 0.5 * dt;
    int64_t k = 0;
    for (k = 0; k < steps + 1; k++) {
        const double t = k * dt;
        if (hold > 0) {
            if (k % hold == 0) {
                for (int64_t i = 0; i < M * LANES; i++) G[SO + i] = S[i];
                fj_rhs_lanes(t, G);
                for (int64_t i = 0; i < N * LANES; i++) UH[i] = G[UO + i];
                for (int64_t i = 0; i < (M - NX) * LANES; i++) DZH[i] = G[DO + NX * LANES + i];
            }
            for (int64_t i = 0; i < M * LANES; i++) G[SO + i] = S[i];
            for (int64_t i = 0; i < N * LANES; i++) G[GO + i] = UH[i];
            fj_rhs_lanes_given(t, G);
            for (int64_t i = 0; i < NX * LANES; i++) K[i] = G[DO + i];
            for (int64_t i = 0; i < (M - NX) * LANES; i++) K[NX * LANES + i] = DZH[i];
            for (int64_t i = 0; i < N * LANES; i++) U[i] = UH[i];
        } else {
            for (int64_t i = 0; i < M * LANES; i++) G[SO + i] = S[i];
            fj_rhs_lanes(t, G);
            for (int64_t i = 0; i < M * LANES; i++) K[i] = G[DO + i];
            for (int64_t i = 0; i < N * LANES; i++) U[i] = G[UO + i];
        }
        if (k % every == 0) {
            for (int l = 0; l < LANES; l++) {
                if (alive[l] != 0.0) {
                    fj_record_lanes(k_out[l], t, S, U, G, ACC + l * ACC_SIZE, l);
                    k_out[l] += 1;
                }
            }
        }
        if (k == steps) break;
        for (int stage = 0; stage < 3; stage++) {
            const double h = stage < 2 ? half : dt;
            const int64_t kin = stage * M * LANES;
            const int64_t kout = kin + M * LANES;
            for (int64_t i = 0; i < M * LANES; i++) G[SO + i] = S[i] + h * K[kin + i];
            if (hold > 0) {
                for (int64_t i = 0; i < N * LANES; i++) G[GO + i] = UH[i];
                fj_rhs_lanes_given(t + h, G);
                for (int64_t i = 0; i < NX * LANES; i++) K[kout + i] = G[DO + i];
                for (int64_t i = 0; i < (M - NX) * LANES; i++) K[kout + NX * LANES + i] = DZH[i];
            } else {
                fj_rhs_lanes(t + h, G);
                for (int64_t i = 0; i < M * LANES; i++) K[kout + i] = G[DO + i];
            }
        }
        for (int64_t i = 0; i < M * LANES; i++)
            TMP[i] = S[i] + (dt / 6.0) * (K[i] + 2.0 * K[M * LANES + i] + 2.0 * K[2 * M * LANES + i]
                                          + K[3 * M * LANES + i]);
        /* per lane, as fused._loop: any non-finite entry (v - v is NaN), and the largest finite
           |entry| of the plant state; in local arrays, which gcc keeps in vector registers */
        double nans[LANES], tops[LANES];
        for (int l = 0; l < LANES; l++) { nans[l] = 0.0; tops[l] = 0.0; }
        for (int64_t i = 0; i < NX; i++) {
            for (int l = 0; l < LANES; l++) {
                const double v = TMP[i * LANES + l];
                nans[l] += v - v;
                double a = fabs(v);
                a = a < INFINITY ? a : 0.0;
                tops[l] = a > tops[l] ? a : tops[l];
            }
        }
        for (int64_t i = NX; i < M; i++) {
            for (int l = 0; l < LANES; l++) {
                const double v = TMP[i * LANES + l];
                nans[l] += v - v;
            }
        }
        int running = 0;
        for (int l = 0; l < LANES; l++) {
            if (alive[l] == 0.0) { keep_[l] = 0.0; continue; }
            int bad = nans[l] == 0.0 ? 0 : 1;
            const double top = tops[l];
            if (bad == 0 && top > max_state) bad = 2;
            keep_[l] = bad == 0 ? 1.0 : 0.0;
            if (bad) {
                if (k % every != 0) {
                    fj_record_lanes(k_out[l], t, S, U, G, ACC + l * ACC_SIZE, l);
                    k_out[l] += 1;
                }
                ENDS[l * 4] = (double)k_out[l];
                ENDS[l * 4 + 1] = (double)k;
                ENDS[l * 4 + 2] = (double)bad;
                ENDS[l * 4 + 3] = top;
                alive[l] = 0.0;
            } else {
                running = 1;
            }
        }
        int every_lane = 1; /* the common case: a plain copy, no select per entry */
        for (int l = 0; l < LANES; l++) every_lane &= keep_[l] != 0.0;
        if (every_lane) {
            for (int64_t i = 0; i < M * LANES; i++) S[i] = TMP[i];
        } else {
            for (int64_t i = 0; i < M; i++)
                for (int l = 0; l < LANES; l++)
                    S[i * LANES + l] = keep_[l] != 0.0 ? TMP[i * LANES + l] : S[i * LANES + l];
        }
        if (!running) break;
    }
    for (int l = 0; l < LANES; l++) {
        if (alive[l] != 0.0) {
            ENDS[l * 4] = (double)k_out[l];
            ENDS[l * 4 + 1] = (double)k;
            ENDS[l * 4 + 2] = 0.0;
            ENDS[l * 4 + 3] = 0.0;
        }
    }
}

/* Groups g0 .. g1-1 of the runs b = 0 .. count-1 (parameters pfs[b], extended), LANES at a time;
   as _batch_lanes of the numba form, one range of groups per call (per thread). */
void fj_batch_lanes(int64_t g0, int64_t g1, int64_t count, const double *s0s, double dt, int64_t steps, int64_t every,
                    int64_t hold, double max_state, const double *pfs, double *accs, double *ends, double *scratch)
{
    double *G = scratch, *rest = G + GSIZE;
    double *ACC = rest + M * LANES + 4 * M * LANES + M * LANES + 2 * N * LANES + (M - NX) * LANES + 1 + 4 * LANES;
    double *ENDS = ACC + LANES * ACC_SIZE, *S0 = ENDS + 4 * LANES;
    for (int64_t g = g0; g < g1; g++) {
        for (int64_t i = 0; i < GSIZE; i++) G[i] = 0.0;
        for (int l = 0; l < LANES; l++) {
            int64_t b = g * LANES + l;
            b = b < count - 1 ? b : count - 1; /* a short last group repeats its last run */
            for (int64_t i = 0; i < M; i++) S0[l * M + i] = s0s[b * M + i];
            for (int64_t j = 0; j < EXTENDED; j++) G[j * LANES + l] = pfs[b * EXTENDED + j];
        }
        for (int64_t i = 0; i < 4 * LANES; i++) ENDS[i] = 0.0;
        fj_group(S0, dt, steps, every, hold, max_state, G, ACC, ENDS, rest);
        for (int l = 0; l < LANES; l++) {
            const int64_t b = g * LANES + l;
            if (b < count) {
                for (int64_t i = 0; i < ACC_SIZE; i++) accs[b * ACC_SIZE + i] = ACC[l * ACC_SIZE + i];
                for (int64_t i = 0; i < 4; i++) ends[b * 4 + i] = ENDS[l * 4 + i];
            }
        }
    }
}
"""
