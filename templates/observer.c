/*
 * The observer's entry points (see NAME_observer.h). Dense loops over compile-time sizes,
 * scratch in the caller's struct; results are committed only after every check passed.
 * Copied verbatim into NAME_observer.c after the observer's data and the #defines that give
 * this file's names the controller's prefix (ctl_observer_update is NAME_observer_update,
 * CTL_OBS_NS is NAME_OBS_NS); its configuration, defined in NAME_observer.c: CTL_OBS_FABS,
 * CTL_OBS_SQRT, CTL_OBS_ZERO, CTL_OBS_ONE, CTL_OBS_HALF, CTL_OBS_GUARD, CTL_OBS_GATE,
 * CTL_OBS_MAX_STD, CTL_OBS_STEADY_TOL, CTL_OBS_INIT_TRANSIENT, CTL_OBS_HUGE and CTL_OBS_PD_TOL.
 * A candidate update whose estimate is not finite and within CTL_OBS_GUARD, or whose
 * covariance is not finite and positive definite, is not committed: the filter restarts
 * (ctl_obs_restart) and the observer reports itself lost until a correction succeeds.
 */

static void ctl_obs_matmul(const mpcgen_real *A, const mpcgen_real *B, mpcgen_real *C, int n, int k,
                           int m, int transB)
{
    /* C (n x m) = A (n x k) * B (k x m), or A * B' with B (m x k) when transB */
    int i, j, l;
    for (i = 0; i < n; ++i) {
        for (j = 0; j < m; ++j) {
            mpcgen_real acc = CTL_OBS_ZERO;
            for (l = 0; l < k; ++l) {
                acc += A[i * k + l] * (transB ? B[j * k + l] : B[l * m + j]);
            }
            C[i * m + j] = acc;
        }
    }
}

static void ctl_obs_predict(const mpcgen_real *s, const mpcgen_real *u, mpcgen_real *out)
{
    int i, j;
    for (i = 0; i < CTL_OBS_NS; ++i) {
        mpcgen_real acc = ctl_obs_co[i];
        for (j = 0; j < CTL_OBS_NS; ++j) {
            acc += ctl_obs_Ao[i * CTL_OBS_NS + j] * s[j];
        }
        for (j = 0; j < CTL_OBS_NU; ++j) {
            acc += ctl_obs_Bo[i * CTL_OBS_NU + j] * u[j];
        }
        out[i] = acc;
    }
}

static int ctl_obs_valid(const mpcgen_real *v, int n)
{
    int i, ok = 1;
    for (i = 0; i < n; ++i) {
        ok &= CTL_OBS_FABS(v[i]) <= CTL_OBS_GUARD;
    }
    return ok;
}

/* 1 when the NS x NS matrix P is finite and positive definite: a Cholesky factorisation in
 * the scratch L succeeds with every squared pivot above CTL_OBS_PD_TOL times its diagonal entry
 * (a covariance singular to rounding is not positive definite) */
static int ctl_obs_positive_definite(const mpcgen_real *P, mpcgen_real *L)
{
    int i, j, k;
    for (i = 0; i < CTL_OBS_NS * CTL_OBS_NS; ++i) {
        if (!(CTL_OBS_FABS(P[i]) <= CTL_OBS_HUGE)) {
            return 0;
        }
        L[i] = P[i];
    }
    for (j = 0; j < CTL_OBS_NS; ++j) {
        mpcgen_real d = L[j * CTL_OBS_NS + j];
        for (k = 0; k < j; ++k) {
            d -= L[j * CTL_OBS_NS + k] * L[j * CTL_OBS_NS + k];
        }
        if (!(d > CTL_OBS_PD_TOL * P[j * CTL_OBS_NS + j])) {
            return 0;
        }
        d = CTL_OBS_SQRT(d);
        L[j * CTL_OBS_NS + j] = d;
        for (i = j + 1; i < CTL_OBS_NS; ++i) {
            mpcgen_real v = L[i * CTL_OBS_NS + j];
            for (k = 0; k < j; ++k) {
                v -= L[i * CTL_OBS_NS + k] * L[j * CTL_OBS_NS + k];
            }
            L[i * CTL_OBS_NS + j] = v / d;
        }
    }
    return 1;
}

/* The input applied j steps before the newest one in the ring. */
static const mpcgen_real *ctl_obs_back(const ctl_observer *o, int j)
{
    return &o->ubuf[((o->head + CTL_OBS_MAX_DELAY - j) % (CTL_OBS_MAX_DELAY + 1)) * CTL_OBS_NU];
}

/* x = the prediction of xd over the buffered inputs, ystd from P */
static void ctl_obs_refresh(ctl_observer *o)
{
    int i, j, k;
    mpcgen_real *a = o->x;
    for (i = 0; i < CTL_OBS_NS; ++i) {
        a[i] = o->xd[i];
    }
    for (k = o->delay - 1; k >= 0; --k) {
        ctl_obs_predict(a, ctl_obs_back(o, k), o->internal_xd);
        for (i = 0; i < CTL_OBS_NS; ++i) {
            a[i] = o->internal_xd[i];
        }
    }
    for (i = 0; i < CTL_OBS_NY; ++i) {
        mpcgen_real v = CTL_OBS_ZERO;
        for (j = 0; j < CTL_OBS_NS; ++j) {
            for (k = 0; k < CTL_OBS_NS; ++k) {
                v += ctl_obs_Cy[i * CTL_OBS_NS + j] * o->P[j * CTL_OBS_NS + k]
                     * ctl_obs_Cy[i * CTL_OBS_NS + k];
            }
        }
        o->ystd[i] = v > CTL_OBS_ZERO ? CTL_OBS_SQRT(v) : CTL_OBS_ZERO;
    }
}

int ctl_observer_init(ctl_observer *o, const mpcgen_real *x0)
{
    int i, ok = x0 == 0 || ctl_obs_valid(x0, CTL_OBS_NXM);
    for (i = 0; i < CTL_OBS_NS; ++i) {
        o->xd[i] = (ok && x0 != 0 && i < CTL_OBS_NXM) ? x0[i] : CTL_OBS_ZERO;
    }
    for (i = 0; i < CTL_OBS_NS * CTL_OBS_NS; ++i) {
#if CTL_OBS_INIT_TRANSIENT
        o->P[i] = ctl_obs_Pi[i]; /* an uncertain start: the full filter until near P0 */
#else
        o->P[i] = ctl_obs_P0[i];
#endif
    }
    for (i = 0; i < (CTL_OBS_MAX_DELAY + 1) * CTL_OBS_NU; ++i) {
        o->ubuf[i] = ctl_obs_u0[i % CTL_OBS_NU]; /* as if u_ref had been applied */
    }
    o->gated = 0;
    o->steady = !CTL_OBS_INIT_TRANSIENT;
    o->lost = !ok; /* a refused x0: the estimate starts at 0 and is lost until corrected */
    o->head = 0;
    o->delay = CTL_OBS_DELAY;
    ctl_obs_refresh(o);
    return ok ? CTL_OBS_CORRECTED : CTL_OBS_BAD_INPUT;
}

int ctl_observer_set_delay(ctl_observer *o, int steps)
{
    if (steps < 0 || steps > CTL_OBS_MAX_DELAY) {
        return CTL_OBS_BAD_INPUT;
    }
    o->delay = steps;
    ctl_obs_refresh(o);
    return CTL_OBS_CORRECTED;
}

/* Cholesky of S in place (lower triangle); 0 when a pivot is not positive */
static int ctl_obs_cholesky(mpcgen_real *S)
{
    int i, j, k;
    for (j = 0; j < CTL_OBS_NM; ++j) {
        mpcgen_real d = S[j * CTL_OBS_NM + j];
        for (k = 0; k < j; ++k) {
            d -= S[j * CTL_OBS_NM + k] * S[j * CTL_OBS_NM + k];
        }
        if (!(d > CTL_OBS_ZERO)) {
            return 0;
        }
        d = CTL_OBS_SQRT(d);
        S[j * CTL_OBS_NM + j] = d;
        for (i = j + 1; i < CTL_OBS_NM; ++i) {
            mpcgen_real v = S[i * CTL_OBS_NM + j];
            for (k = 0; k < j; ++k) {
                v -= S[i * CTL_OBS_NM + k] * S[j * CTL_OBS_NM + k];
            }
            S[i * CTL_OBS_NM + j] = v / d;
        }
    }
    return 1;
}

/* A failed update restarts the filter: P at Pr (the init covariance widened, so that the next
 * frames pull the estimate to the measurements) in the full filter, the next fresh frame
 * accepted whatever its innovation, lost until a correction succeeds; the estimate is kept,
 * or restarts at zero (as init without x0) when its prediction is not finite and within the
 * guard. Neither the estimate's time nor the input history moves: the caller predicts
 * through (fresh = 0), as after a bad input. */
static void ctl_obs_restart(ctl_observer *o, const mpcgen_real *u_del)
{
    int i, ok;
    ctl_obs_predict(o->xd, u_del, o->internal_xd);
    ok = ctl_obs_valid(o->internal_xd, CTL_OBS_NS);
    for (i = 0; i < CTL_OBS_NS; ++i) {
        o->xd[i] = ok ? o->xd[i] : CTL_OBS_ZERO;
    }
    for (i = 0; i < CTL_OBS_NS * CTL_OBS_NS; ++i) {
        o->P[i] = ctl_obs_Pr[i];
    }
    o->steady = 0;
    o->gated = CTL_OBS_GATE_RESET;
    o->lost = 1;
    ctl_obs_refresh(o);
}

/* The innovation of a fresh frame against the predicted estimate internal_xd:
 * nu = y - (Cm xd + Dm u_del + em) */
static void ctl_obs_innovation(const ctl_observer *o, const mpcgen_real *y,
                               const mpcgen_real *u_del, mpcgen_real *nu)
{
    int i, j;
    for (i = 0; i < CTL_OBS_NM; ++i) {
        mpcgen_real v = y[i] - ctl_obs_em[i];
        for (j = 0; j < CTL_OBS_NS; ++j) {
            v -= ctl_obs_Cm[i * CTL_OBS_NS + j] * o->internal_xd[j];
        }
        for (j = 0; j < CTL_OBS_NU; ++j) {
            v -= ctl_obs_Dm[i * CTL_OBS_NU + j] * u_del[j];
        }
        nu[i] = v;
    }
}

/* 1 when the gate is on (CTL_OBS_GATE > 0 and not reset by a run of gated frames) and an
 * innovation is beyond CTL_OBS_GATE standard deviations; s2[i * stride] is the variance of
 * innovation i */
static int ctl_obs_outlier(const ctl_observer *o, const mpcgen_real *nu, const mpcgen_real *s2,
                           int stride)
{
    int out = 0;
    if (CTL_OBS_GATE > CTL_OBS_ZERO && o->gated < CTL_OBS_GATE_RESET) {
        int i;
        for (i = 0; i < CTL_OBS_NM; ++i) {
            out |= nu[i] * nu[i] > CTL_OBS_GATE * CTL_OBS_GATE * s2[i * stride];
        }
    }
    return out;
}

/* The steady-state filter: the precomputed gain L corrects internal_xd by L nu unless the
 * frame is gated, and the candidate covariance P is P0 after a correction, else Pp. */
static int ctl_obs_steady_step(ctl_observer *o, int fresh, const mpcgen_real *nu, mpcgen_real *P)
{
    int i, status;
    if (fresh && !ctl_obs_outlier(o, nu, ctl_obs_Sss, 1)) {
        for (i = 0; i < CTL_OBS_NS; ++i) {
            mpcgen_real v = CTL_OBS_ZERO;
            int j;
            for (j = 0; j < CTL_OBS_NM; ++j) {
                v += ctl_obs_L[i * CTL_OBS_NM + j] * nu[j];
            }
            o->internal_xd[i] += v;
        }
        status = CTL_OBS_CORRECTED;
    } else {
        status = fresh ? CTL_OBS_GATED : CTL_OBS_PREDICTED;
    }
    for (i = 0; i < CTL_OBS_NS * CTL_OBS_NS; ++i) {
        P[i] = status == CTL_OBS_CORRECTED ? ctl_obs_P0[i] : ctl_obs_Pp[i];
    }
    return status;
}

/* The gain: K' (NM x NS) holds Cm P and S the Cholesky factor of Cm P Cm' + V; solves
 * S K' = Cm P column by column (forward, then backward substitution), so K' = S^-1 Cm P. */
static void ctl_obs_gain(mpcgen_real *K, const mpcgen_real *S)
{
    int i, j, k;
    for (j = 0; j < CTL_OBS_NS; ++j) {
        for (i = 0; i < CTL_OBS_NM; ++i) {
            mpcgen_real v = K[i * CTL_OBS_NS + j];
            for (k = 0; k < i; ++k) {
                v -= S[i * CTL_OBS_NM + k] * K[k * CTL_OBS_NS + j];
            }
            K[i * CTL_OBS_NS + j] = v / S[i * CTL_OBS_NM + i];
        }
        for (i = CTL_OBS_NM - 1; i >= 0; --i) {
            mpcgen_real v = K[i * CTL_OBS_NS + j];
            for (k = i + 1; k < CTL_OBS_NM; ++k) {
                v -= S[k * CTL_OBS_NM + i] * K[k * CTL_OBS_NS + j];
            }
            K[i * CTL_OBS_NS + j] = v / S[i * CTL_OBS_NM + i];
        }
    }
}

/* The correction of the full filter: internal_xd += K nu, with the gain as K' (NM x NS) */
static void ctl_obs_correct(ctl_observer *o, const mpcgen_real *K, const mpcgen_real *nu)
{
    int i, j;
    for (j = 0; j < CTL_OBS_NS; ++j) {
        mpcgen_real v = CTL_OBS_ZERO;
        for (i = 0; i < CTL_OBS_NM; ++i) {
            v += K[i * CTL_OBS_NS + j] * nu[i];
        }
        o->internal_xd[j] += v;
    }
}

/* The corrected covariance in Joseph form: T = I - K Cm; P = T P T' + K V K' (T scratch) */
static void ctl_obs_joseph(ctl_observer *o, const mpcgen_real *K, mpcgen_real *P, mpcgen_real *T)
{
    int i, j, k, l;
    for (i = 0; i < CTL_OBS_NS; ++i) {
        for (j = 0; j < CTL_OBS_NS; ++j) {
            mpcgen_real v = (i == j) ? CTL_OBS_ONE : CTL_OBS_ZERO;
            for (k = 0; k < CTL_OBS_NM; ++k) {
                v -= K[k * CTL_OBS_NS + i] * ctl_obs_Cm[k * CTL_OBS_NS + j];
            }
            T[i * CTL_OBS_NS + j] = v;
        }
    }
    ctl_obs_matmul(T, P, o->internal_TP, CTL_OBS_NS, CTL_OBS_NS, CTL_OBS_NS, 0);
    ctl_obs_matmul(o->internal_TP, T, P, CTL_OBS_NS, CTL_OBS_NS, CTL_OBS_NS, 1);
    for (i = 0; i < CTL_OBS_NS; ++i) {
        for (j = 0; j < CTL_OBS_NS; ++j) {
            mpcgen_real v = CTL_OBS_ZERO;
            for (k = 0; k < CTL_OBS_NM; ++k) {
                mpcgen_real kv = CTL_OBS_ZERO;
                for (l = 0; l < CTL_OBS_NM; ++l) {
                    kv += ctl_obs_V[k * CTL_OBS_NM + l] * K[l * CTL_OBS_NS + j];
                }
                v += K[k * CTL_OBS_NS + i] * kv;
            }
            P[i * CTL_OBS_NS + j] += v;
        }
    }
}

/* The full (time-varying) filter: the candidate covariance P = Ao P Ao' + W; with a fresh
 * frame S = Cm P Cm' + V, the gate, the gain and the correction. CTL_OBS_NUMERICAL_ERROR when
 * S or the candidate covariance is not finite and positive definite. */
static int ctl_obs_full_step(ctl_observer *o, int fresh, const mpcgen_real *nu, mpcgen_real *P)
{
    int i, status = CTL_OBS_PREDICTED;
    mpcgen_real *T = o->internal_T, *K = o->internal_K, *S = o->internal_S;
    ctl_obs_matmul(ctl_obs_Ao, o->P, T, CTL_OBS_NS, CTL_OBS_NS, CTL_OBS_NS, 0);
    ctl_obs_matmul(T, ctl_obs_Ao, P, CTL_OBS_NS, CTL_OBS_NS, CTL_OBS_NS, 1);
    for (i = 0; i < CTL_OBS_NS * CTL_OBS_NS; ++i) {
        P[i] += ctl_obs_W[i];
    }
    if (fresh) {
        /* K' (NM x NS) = Cm P, then S = Cm P Cm' + V */
        ctl_obs_matmul(ctl_obs_Cm, P, K, CTL_OBS_NM, CTL_OBS_NS, CTL_OBS_NS, 0);
        ctl_obs_matmul(K, ctl_obs_Cm, S, CTL_OBS_NM, CTL_OBS_NS, CTL_OBS_NM, 1);
        for (i = 0; i < CTL_OBS_NM * CTL_OBS_NM; ++i) {
            S[i] += ctl_obs_V[i];
        }
        if (ctl_obs_outlier(o, nu, S, CTL_OBS_NM + 1)) { /* the variances: S's diagonal */
            status = CTL_OBS_GATED;
        } else if (!ctl_obs_cholesky(S)) {
            return CTL_OBS_NUMERICAL_ERROR;
        } else {
            ctl_obs_gain(K, S);
            ctl_obs_correct(o, K, nu);
            ctl_obs_joseph(o, K, P, T);
            status = CTL_OBS_CORRECTED;
        }
    }
    return ctl_obs_positive_definite(P, o->internal_TP) ? status : CTL_OBS_NUMERICAL_ERROR;
}

/* Commit a candidate: the count of gated frames, lost and steady (a full filter's covariance
 * back near the steady state, within CTL_OBS_STEADY_TOL, is the steady state), the estimate,
 * the covariance symmetrised, and u into the input ring. */
static void ctl_obs_commit(ctl_observer *o, int status, mpcgen_real *P, const mpcgen_real *u)
{
    int i, j;
    if (status == CTL_OBS_GATED) {
        o->gated += 1;
    } else if (status == CTL_OBS_CORRECTED) {
        o->gated = 0;
    }
    o->lost = o->lost && status != CTL_OBS_CORRECTED;
    if (o->steady) {
        o->steady = status == CTL_OBS_CORRECTED;
    } else if (status == CTL_OBS_CORRECTED) {
        int near = 1;
        for (i = 0; i < CTL_OBS_NS * CTL_OBS_NS; ++i) {
            near &= CTL_OBS_FABS(P[i] - ctl_obs_P0[i]) <= CTL_OBS_STEADY_TOL;
        }
        if (near) {
            for (i = 0; i < CTL_OBS_NS * CTL_OBS_NS; ++i) {
                P[i] = ctl_obs_P0[i];
            }
            o->steady = 1;
        }
    }
    for (i = 0; i < CTL_OBS_NS; ++i) {
        o->xd[i] = o->internal_xd[i];
        for (j = 0; j < CTL_OBS_NS; ++j) {
            mpcgen_real sum = P[i * CTL_OBS_NS + j] + P[j * CTL_OBS_NS + i];
            o->P[i * CTL_OBS_NS + j] = CTL_OBS_HALF * sum;
        }
    }
    for (i = 0; i < CTL_OBS_NU; ++i) { /* u replaces the oldest input, which becomes the newest */
        o->ubuf[o->head * CTL_OBS_NU + i] = u[i];
    }
    o->head = (o->head + 1) % (CTL_OBS_MAX_DELAY + 1);
    ctl_obs_refresh(o);
}

int ctl_observer_update(ctl_observer *o, const mpcgen_real *y, int fresh, const mpcgen_real *u)
{
    int status;
    const mpcgen_real *u_del;
    if (!ctl_obs_valid(u, CTL_OBS_NU) || (fresh && !ctl_obs_valid(y, CTL_OBS_NM))) {
        return CTL_OBS_BAD_INPUT;
    }
    /* u_del: the input applied over the step that ends at the measurement time (the buffer
     * is shifted by one at the commit) */
    u_del = (o->delay > 0) ? ctl_obs_back(o, o->delay - 1) : u;
    /* predict into scratch: internal_xd, then the innovation of a fresh frame */
    ctl_obs_predict(o->xd, u_del, o->internal_xd);
    if (fresh) {
        ctl_obs_innovation(o, y, u_del, o->internal_nu);
    }
    status = o->steady ? ctl_obs_steady_step(o, fresh, o->internal_nu, o->internal_P)
                       : ctl_obs_full_step(o, fresh, o->internal_nu, o->internal_P);
    /* a candidate is committed only with its estimate finite and within the guard */
    if (status == CTL_OBS_NUMERICAL_ERROR || !ctl_obs_valid(o->internal_xd, CTL_OBS_NS)) {
        ctl_obs_restart(o, u_del);
        return CTL_OBS_NUMERICAL_ERROR;
    }
    ctl_obs_commit(o, status, o->internal_P, u);
    return status;
}

void ctl_observer_mpc_input(const ctl_observer *o, const mpcgen_real *u_ref, mpcgen_real *x,
                            mpcgen_real *ud)
{
    int i, j;
    for (i = 0; i < CTL_OBS_NXM + CTL_OBS_ND; ++i) {
        x[i] = o->x[i];
    }
    for (i = 0; i < CTL_OBS_NU; ++i) {
        mpcgen_real v = u_ref[i];
        for (j = 0; j < CTL_OBS_ND; ++j) {
            v += ctl_obs_T[i * CTL_OBS_ND + j] * o->x[CTL_OBS_NXM + j];
        }
        ud[i] = v;
    }
}

int ctl_observer_healthy(const ctl_observer *o)
{
    int i, ok = !o->lost && ctl_obs_valid(o->x, CTL_OBS_NS);
    for (i = 0; i < CTL_OBS_NY; ++i) {
        ok &= o->ystd[i] <= CTL_OBS_MAX_STD;
    }
    return ok;
}
