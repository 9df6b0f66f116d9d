/* dualqp.c -- dense dual active-set QP solver (Goldfarb & Idnani 1983), plain C99, no malloc.
 *
 * Problem
 * -------
 *     minimise  1/2 z' H z + g' z      over z in R^nv
 *     s.t.      lo_i - s_{sigma(i)} <= a_i' z <= hi_i + s_{sigma(i)}     i = 0..m-1
 *
 * where s_k = z[k] is a variable of z that acts as the slack of row i (slack[i] = sigma(i) >= 0),
 * or there is no slack (slack[i] = -1, a hard row). lo_i may be -INFINITY, hi_i +INFINITY
 * (one-sided or free rows); lo_i == hi_i (equality) is handled as two inequalities. Every row
 * gives (up to) two "sides", each an inequality n' z >= b:
 *     lower side (side 0):  n = +a_i + e_sigma,  b = +lo_i      (a_i' z + s >= lo)
 *     upper side (side 1):  n = -a_i + e_sigma,  b = -hi_i      (-a_i' z + s >= -hi)
 * (e_sigma is absent for a hard row). Slack nonnegativity is NOT implied: give it as ordinary
 * rows (a_i = e_sigma, lo = 0, hi = +inf, slack = -1).
 *
 * H enters only through J0 (nv x nv, column-major) with H^{-1} = J0 J0' (J0 = L^{-T}, H = L L').
 * The rows a_i are the columns of the CCS matrix A' (nv x m): colind (m+1), row (nnz, strictly
 * increasing within each column, as CasADi's and scipy's canonical sparsity are), val (nnz).
 *
 * Interface
 * ---------
 *   int  dualqp_solve(nv, m, J0, g, colind, row, val, lo, hi, slack, max_iter, tol,
 *                     prio, stop, stop_context, z, lam, iterations, cost, w, iw);
 *   long dualqp_work_size(nv, m);    doubles needed in w  (2 nv^2 + 5 nv + 2 + 3 m)
 *   long dualqp_iwork_size(nv, m);   ints needed in iw    (nv + 1 + m)
 *   returns 0 optimal, 1 infeasible, 2 max_iter reached, 3 bad input (NaN/Inf in J0, g, val,
 *   NaN in lo/hi, nv < 1, m < 0, tol <= 0, an index out of range or rows not increasing
 *   within a column, a prio entry outside
 *   {-1, 0, 1}, null pointer), 4 stopped by the caller (stop returned nonzero).
 * Outputs: z (nv), lam (m), *iterations (number of primal+dual steps), *cost = 1/2 z'Hz + g'z.
 * On status 1, 2 and 4, z and lam hold the last iterate (dual feasible, not primal feasible).
 *
 * Optional arguments (NULL: not used)
 * -----------------------------------
 * prio (m ints): a preferred side per row, +1 lower, -1 upper, 0 none, e.g. the signs of the
 *   previous solution's lam (a warm start from the previous active set). Step 1 below picks the
 *   most violated PREFERRED side while there is one, and the most violated side otherwise. The
 *   dual method may add any violated side (each add raises the dual objective; Goldfarb and
 *   Idnani, Sec. 3), so the result is the same optimum; only the path to it changes. A good
 *   prio saves the adds of sides that are dropped later; a wrong one costs nothing but order.
 * stop(stop_context): called before every iteration; nonzero ends the solve with status 4 (a
 *   time budget: the caller's clock, since plain C99 has none without libc).
 *
 * Sign convention of lam (the KKT conditions the solution satisfies)
 * ------------------------------------------------------------------
 * lam_i > 0: the lower side of row i is active, lam_i = its multiplier u_i >= 0;
 * lam_i < 0: the upper side is active, lam_i = -(its multiplier); lam_i = 0: row inactive. Then
 *
 *     H z + g - sum_i ( lam_i a_i + |lam_i| e_sigma(i) ) = 0        (e_sigma(i) = 0 for hard rows)
 *
 * with lam_i (a_i' z - lo_i + s) = 0 for lam_i > 0, lam_i (a_i' z - hi_i - s) = 0 for lam_i < 0.
 * Limitation: if BOTH sides of a row are active at once (possible only for a row with a slack,
 * e.g. a soft equality lo == hi with s = 0), lam_i = u_lo - u_hi and the slack term of that row is
 * (u_lo + u_hi) e_sigma, which lam alone cannot express; the solution z is still exact.
 *
 * Tolerance: a side is violated when (b - n' z) / ||n|| > tol, i.e. the Euclidean distance of z
 * to the side's half-space in z-space exceeds tol. This scale is invariant to the caller scaling
 * a row (and its bounds) and costs nothing per iteration (the norms are computed once per call);
 * normalising by ||J' n|| (the H^{-1} metric) would cost O(nv nnz) per row per iteration. A side
 * with n = 0 (a zero hard row) is checked once: infeasible if b > tol, otherwise ignored.
 *
 * Algorithm (Goldfarb & Idnani, Math. Programming 27 (1983) 1-33), product form
 * -----------------------------------------------------------------------------
 * Active set A (q sides, normals N = [n_1..n_q], multipliers u >= 0). Keep J = J0 Q (Q orthogonal)
 * and an upper-triangular q x q R with J' N = [R; 0]; J = [J1 J2] (J1: first q columns). Then
 * J2 J2' is the reduced inverse Hessian (H^{-1} restricted to N' dz = 0) and R^{-1} J1' the
 * pseudo-inverse N* = (N' H^{-1} N)^{-1} N' H^{-1}.
 *   0. z = -J0 J0' g (the unconstrained minimum), q = 0, J = J0.
 *   1. Pick the most violated side p (above); none -> optimal. u+ = (u, 0).
 *   2. d = J' n_p (sparse: d_j = sum over the nonzeros r of n_p of J[r,j] n_r);
 *      primal direction dz = J2 d2 (= H^{-1} projected n_p), dual direction r = R^{-1} d1.
 *   3. Partial (dual) step t1 = min over r_j > 0 of u+_j / r_j (blocking side k);
 *      full step t2 = (b_p - n_p' z) / (dz' n_p), dz' n_p = ||d2||^2; t2 = inf if d2 = 0
 *      (n_p linearly dependent on the active normals: then only the dual step is possible).
 *      t1 = t2 = inf -> infeasible (no dual ascent direction is bounded: the dual is unbounded).
 *   4. t = min(t1, t2); z += t dz; u+ += t (-r, 1); cost += t ||d2||^2 (t/2 + u+_p before).
 *      t = t2: add p (an orthogonal transformation of J2's columns maps d2 to rho e_1, R gets
 *      the column (d1, rho)); go to 1. t = t1: drop k (delete R's column k, restore the
 *      triangle with Givens rotations of rows k.., applied to J's columns too); go to 2.
 *      The add uses one Householder reflection instead of the paper's nv-q-1 Givens rotations:
 *      both are orthogonal (same stability); the reflection reuses dz = J2 d2 and costs a third
 *      (measured on the MPC-size benchmark, nv = 160, m = 700: 1.25 ms -> 1.06 ms per solve).
 * Each step 2-4 counts as one iteration.
 */
#include <math.h>
#include <string.h>

#ifndef DUALQP_API
#define DUALQP_API /* the controller includes this file with #define DUALQP_API static */
#endif

/* n_p is treated as linearly dependent on the active normals when ||d2|| <= DEP_TOL ||d||:
 * rounding in the rotations leaves ||d2|| ~ 1e-16 sqrt(nv) ||d|| for an exactly dependent normal. */
#define DUALQP_DEP_TOL 1e-11

DUALQP_API long dualqp_work_size(int nv, int m)
{
    return 2L * nv * nv + 5L * nv + 2L + 3L * m;
}

DUALQP_API long dualqp_iwork_size(int nv, int m)
{
    return (long)nv + 1L + m;
}

/* x' y with four partial sums (a single sum is latency-bound: one dependent add per entry). */
static double dqp_dot(int n, const double* x, const double* y)
{
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int l;
    for (l = 0; l + 4 <= n; l += 4) {
        s0 += x[l] * y[l];
        s1 += x[l + 1] * y[l + 1];
        s2 += x[l + 2] * y[l + 2];
        s3 += x[l + 3] * y[l + 3];
    }
    for (; l < n; ++l) s0 += x[l] * y[l];
    return (s0 + s1) + (s2 + s3);
}

/* a_i' x: a contiguous row (its nonzeros at consecutive indices, DQP_RUN set in flag[i], as the
 * condensed MPC rows mostly are) as a dense dot, which the compiler packs into SIMD pairs;
 * otherwise the indexed sum (measured on the Panda MPC's QP: the row products of step 1 were
 * 43 % of the solver's instructions as indexed sums) */
#define DQP_RUN 4
static double dqp_row_dot(int i, const int* colind, const int* row, const double* val,
                          const int* flag, const double* x)
{
    const int k0 = colind[i], k1 = colind[i + 1];
    double s = 0.0;
    int k;
    if (flag[i] & DQP_RUN) return dqp_dot(k1 - k0, val + k0, x + row[k0]);
    for (k = k0; k < k1; ++k) s += val[k] * x[row[k]];
    return s;
}

/* d = J' n for side `side` of row i: d_j = sgn * sum_k J[row_k, j] val_k + J[sigma, j]. */
static void dqp_jtn(int nv, const double* J, int i, int side, const int* colind, const int* row,
                    const double* val, const int* slack, const int* flag, double* d)
{
    const double sgn = side ? -1.0 : 1.0;
    const int sg = slack[i];
    int j;
    for (j = 0; j < nv; ++j) {
        const double* col = J + (long)j * nv;
        d[j] = sgn * dqp_row_dot(i, colind, row, val, flag, col) + (sg >= 0 ? col[sg] : 0.0);
    }
}

/* n' z for side `side` of row i, given az = a_i' z. */
static double dqp_nz(double az, int side, int sg, const double* z)
{
    return (side ? -az : az) + (sg >= 0 ? z[sg] : 0.0);
}

/* y <- y + a x: the O(nv^2) work of an iteration is these axpys. Unrolled by 4 (x, y never
 * overlap: restrict) so that -O2 (which does not vectorise plain loops in GCC 12) packs it into
 * SIMD pairs (measured on the MPC-size QP in a C loop: 0.99 ms -> 0.73 ms per solve). */
static void dqp_axpy(int n, double a, const double* restrict x, double* restrict y)
{
    int l;
    for (l = 0; l + 4 <= n; l += 4) {
        y[l] += a * x[l];
        y[l + 1] += a * x[l + 1];
        y[l + 2] += a * x[l + 2];
        y[l + 3] += a * x[l + 3];
    }
    for (; l < n; ++l) y[l] += a * x[l];
}

/* every x[0..n-1] finite: x - x is 0 for a finite x and NaN for Inf or NaN, summed in four
 * partial sums (packed into SIMD pairs; a test per entry costs five times as many instructions) */
static int dqp_all_finite(long n, const double* x)
{
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    long l;
    for (l = 0; l + 4 <= n; l += 4) {
        s0 += x[l] - x[l];
        s1 += x[l + 1] - x[l + 1];
        s2 += x[l + 2] - x[l + 2];
        s3 += x[l + 3] - x[l + 3];
    }
    for (; l < n; ++l) s0 += x[l] - x[l];
    return (s0 + s1) + (s2 + s3) == 0.0;
}

/* rotate columns x, y of length n: x <- c x + s y, y <- -s x + c y */
static void dqp_rot(int n, double* restrict x, double* restrict y, double c, double s)
{
    int l;
    for (l = 0; l < n; ++l) {
        const double a = x[l], b = y[l];
        x[l] = c * a + s * b;
        y[l] = -s * a + c * b;
    }
}

/* Delete active side k of q: R's column k, then Givens rotations of rows (j, j+1), j = k..q-2,
 * restore the triangle (applied to J's columns j, j+1 so that J' N = [R; 0] stays true).
 * The multipliers u[0..q] (u[q] = pending side's) and act/flag are shifted/cleared. */
static void dqp_drop(int nv, int k, int* q, double* J, double* R, double* u, int* act, int* flag)
{
    const int qq = *q;
    int j, l;
    flag[act[k] >> 1] &= ~(1 << (act[k] & 1));
    for (j = k; j < qq - 1; ++j) {
        memcpy(R + (long)j * nv, R + (long)(j + 1) * nv, (size_t)(j + 2) * sizeof(double));
        act[j] = act[j + 1];
    }
    for (j = k; j < qq; ++j) u[j] = u[j + 1];
    for (j = k; j < qq - 1; ++j) {
        double* Rj = R + (long)j * nv;
        const double a = Rj[j], b = Rj[j + 1];
        double h, c, s;
        if (b == 0.0) continue;
        h = hypot(a, b);
        c = a / h;
        s = b / h;
        Rj[j] = h;
        Rj[j + 1] = 0.0;
        for (l = j + 1; l < qq - 1; ++l) {
            double* Rl = R + (long)l * nv;
            const double x = Rl[j], y = Rl[j + 1];
            Rl[j] = c * x + s * y;
            Rl[j + 1] = -s * x + c * y;
        }
        dqp_rot(nv, J + (long)j * nv, J + (long)(j + 1) * nv, c, s);
    }
    *q = qq - 1;
}

DUALQP_API int dualqp_solve(int nv, int m, const double* J0, const double* g, const int* colind,
                            const int* row, const double* val, const double* lo, const double* hi,
                            const int* slack, int max_iter, double tol, const int* prio,
                            int (*stop)(void*), void* stop_context, double* z, double* lam,
                            int* iterations, double* cost, double* w, int* iw)
{
    double *J, *R, *d, *dz, *r, *u, *tmp, *az, *nrm;
    int *act, *flag;
    int i, j, k, q = 0, it = 0, status = 0;
    long nnz;
    double f;

    /* ---- input checks ---- */
    if (iterations) *iterations = 0;
    if (nv < 1 || m < 0 || !(tol > 0.0) || !J0 || !g || !colind || !z || !lam || !w || !iw
        || !iterations || !cost || (m > 0 && (!lo || !hi || !slack)))
        return 3;
    if (colind[0] != 0) return 3;
    for (i = 0; i < m; ++i)
        if (colind[i + 1] < colind[i]) return 3;
    nnz = colind[m];
    if (nnz > 0 && (!row || !val)) return 3;
    for (i = 0; i < m; ++i) { /* rows strictly increasing in each column, inside 0..nv-1 */
        const int k0 = colind[i], k1 = colind[i + 1];
        if (k1 > k0 && (row[k0] < 0 || row[k1 - 1] >= nv)) return 3;
        for (k = k0 + 1; k < k1; ++k)
            if (row[k] <= row[k - 1]) return 3;
    }
    if (!dqp_all_finite(nnz, val) || !dqp_all_finite((long)nv * nv, J0) || !dqp_all_finite(nv, g))
        return 3;
    for (i = 0; i < m; ++i)
        if (isnan(lo[i]) || isnan(hi[i]) || slack[i] < -1 || slack[i] >= nv) return 3;
    if (prio)
        for (i = 0; i < m; ++i)
            if (prio[i] < -1 || prio[i] > 1) return 3;

    J = w;
    R = J + (long)nv * nv;
    d = R + (long)nv * nv;
    dz = d + nv;
    r = dz + nv;
    u = r + nv + 1;
    tmp = u + nv + 1;
    az = tmp + nv;
    nrm = az + m;
    act = iw;
    flag = act + nv + 1; /* bit 0: lower side active, bit 1: upper side active, DQP_RUN: a
                          * contiguous row */

    /* ---- side norms ||a_i +- e_sigma|| (once per call); zero sides checked here ---- */
    for (i = 0; i < m; ++i) {
        double ss = 0.0, as = 0.0, n0, n1;
        const int sg = slack[i];
        const int k0 = colind[i], k1 = colind[i + 1];
        ss = dqp_dot(k1 - k0, val + k0, val + k0);
        /* increasing rows: contiguous when the last is count - 1 after the first */
        flag[i] = k1 > k0 && row[k1 - 1] - row[k0] == k1 - k0 - 1 ? DQP_RUN : 0;
        if (sg >= 0 && k1 > k0 && sg >= row[k0] && sg <= row[k1 - 1])
            for (k = k0; k < k1; ++k)
                if (row[k] == sg) as += val[k];
        n0 = sg >= 0 ? ss + 2.0 * as + 1.0 : ss;
        n1 = sg >= 0 ? ss - 2.0 * as + 1.0 : ss;
        /* cancellation (a_i = -+e_sigma) leaves an exact zero or round-off of the squares */
        nrm[2 * i] = n0 > 1e-28 * (ss + 1.0) ? sqrt(n0) : 0.0;
        nrm[2 * i + 1] = n1 > 1e-28 * (ss + 1.0) ? sqrt(n1) : 0.0;
        lam[i] = 0.0;
        if ((nrm[2 * i] == 0.0 && lo[i] > tol) || (nrm[2 * i + 1] == 0.0 && -hi[i] > tol)) status = 1;
        if (lo[i] == INFINITY || hi[i] == -INFINITY) status = 1;
    }

    /* ---- unconstrained minimum z = -J0 J0' g, cost = -1/2 ||J0' g||^2; J = J0 is copied at
     * the first add (a QP whose unconstrained minimum is feasible never copies it) ---- */
    f = 0.0;
    for (j = 0; j < nv; ++j) {
        const double s = dqp_dot(nv, J0 + (long)j * nv, g);
        tmp[j] = s;
        f -= 0.5 * s * s;
    }
    for (k = 0; k < nv; ++k) z[k] = 0.0;
    for (j = 0; j < nv; ++j) {
        const double* col = J0 + (long)j * nv;
        const double s = tmp[j];
        dqp_axpy(nv, -s, col, z);
    }
    if (status) goto done;

    for (;;) {
        /* ---- step 1: most violated preferred side (prio), else most violated side,
         * violation / ||n||. The preferred sides are looked at first and alone: while one is
         * violated the other rows' products a_i' z (most of the work) are not needed ---- */
        int p = -1;
        double best = tol, bp;
        if (prio) {
            for (i = 0; i < m; ++i) {
                const int side = prio[i] == 1 ? 0 : 1;
                const double b = side ? -hi[i] : lo[i];
                double v;
                if (prio[i] == 0 || (flag[i] >> side) & 1 || nrm[2 * i + side] == 0.0
                    || b == -INFINITY)
                    continue;
                v = (b - dqp_nz(dqp_row_dot(i, colind, row, val, flag, z), side, slack[i], z))
                    / nrm[2 * i + side];
                if (v > best) {
                    best = v;
                    p = 2 * i + side;
                }
            }
        }
        if (p < 0) {
            for (i = 0; i < m; ++i) az[i] = dqp_row_dot(i, colind, row, val, flag, z);
            for (i = 0; i < m; ++i) {
                int side;
                for (side = 0; side < 2; ++side) {
                    const double b = side ? -hi[i] : lo[i];
                    double v;
                    if ((flag[i] >> side) & 1 || nrm[2 * i + side] == 0.0 || b == -INFINITY)
                        continue;
                    v = (b - dqp_nz(az[i], side, slack[i], z)) / nrm[2 * i + side];
                    if (v > best) {
                        best = v;
                        p = 2 * i + side;
                    }
                }
            }
        }
        if (p < 0) break; /* primal feasible: optimal */
        bp = (p & 1) ? -hi[p >> 1] : lo[p >> 1];
        u[q] = 0.0;
        if (it == 0) memcpy(J, J0, (size_t)nv * nv * sizeof(double));

        /* ---- steps 2-4 for side p until it is added ---- */
        for (;;) {
            double d2n2 = 0.0, dn2 = 0.0, t1 = INFINITY, t2, t, viol, s;
            int kb = -1;
            if (it >= max_iter) {
                status = 2;
                goto done;
            }
            if (stop && stop(stop_context)) {
                status = 4;
                goto done;
            }
            ++it;
            dqp_jtn(nv, J, p >> 1, p & 1, colind, row, val, slack, flag, d);
            for (j = 0; j < nv; ++j) dn2 += d[j] * d[j];
            for (j = q; j < nv; ++j) d2n2 += d[j] * d[j];
            /* r = R^{-1} d1 by back substitution */
            for (j = q - 1; j >= 0; --j) {
                s = d[j];
                for (k = j + 1; k < q; ++k) s -= R[j + (long)k * nv] * r[k];
                r[j] = s / R[j + (long)j * nv];
            }
            for (j = 0; j < q; ++j)
                if (r[j] > 0.0 && u[j] / r[j] < t1) {
                    t1 = u[j] / r[j];
                    kb = j;
                }
            viol = bp - dqp_nz(0.0, p & 1, slack[p >> 1], z);
            s = dqp_row_dot(p >> 1, colind, row, val, flag, z);
            viol -= (p & 1) ? -s : s;
            t2 = d2n2 <= DUALQP_DEP_TOL * DUALQP_DEP_TOL * dn2 ? INFINITY : viol / d2n2;
            if (t1 == INFINITY && t2 == INFINITY) {
                status = 1;
                goto done;
            }
            t = t1 < t2 ? t1 : t2;
            if (t2 < INFINITY) {
                /* primal step dz = J2 d2 */
                for (k = 0; k < nv; ++k) dz[k] = 0.0;
                for (j = q; j < nv; ++j) {
                    const double* col = J + (long)j * nv;
                    const double dj = d[j];
                    if (dj == 0.0) continue;
                    dqp_axpy(nv, dj, col, dz);
                }
                dqp_axpy(nv, t, dz, z);
                f += t * d2n2 * (0.5 * t + u[q]);
            }
            for (j = 0; j < q; ++j) u[j] -= t * r[j];
            u[q] += t;
            if (t2 <= t1) {
                /* full step: add p. One Householder reflection P = I - beta v v' of J2's columns
                 * maps d2 to rho e_1 (J2 <- J2 P, so J2' n_p = P d2 = rho e_1): v = d2 - rho e_1,
                 * rho = -sign(d_q) ||d2|| (no cancellation in v_1), beta = 2 / v'v. The update
                 * J2 <- J2 - (beta J2 v) v' needs J2 v = J2 d2 - rho J e_q = dz - rho J[:,q],
                 * so the reflection costs one rank-1 update (2 nv (nv-q) flops, a third of the
                 * nv-q-1 Givens rotations' 6 nv (nv-q)). */
                {
                    const double nd2 = sqrt(d2n2);
                    const double rho = d[q] >= 0.0 ? -nd2 : nd2;
                    const double beta = 1.0 / (nd2 * (nd2 + fabs(d[q]))); /* 2 / v'v */
                    const double* Jq = J + (long)q * nv;
                    d[q] -= rho; /* d[q..nv-1] is now v */
                    for (k = 0; k < nv; ++k) tmp[k] = beta * (dz[k] - rho * Jq[k]);
                    for (j = q; j < nv; ++j) {
                        double* col = J + (long)j * nv;
                        const double vj = d[j];
                        if (vj == 0.0) continue;
                        dqp_axpy(nv, -vj, tmp, col);
                    }
                    d[q] = rho;
                }
                memcpy(R + (long)q * nv, d, (size_t)(q + 1) * sizeof(double));
                act[q] = p;
                flag[p >> 1] |= 1 << (p & 1);
                ++q;
                break;
            }
            /* partial step: the blocking side kb leaves the active set (u[kb] reached 0) */
            u[kb] = 0.0;
            dqp_drop(nv, kb, &q, J, R, u, act, flag);
        }
    }

done:
    for (i = 0; i < m; ++i) lam[i] = 0.0;
    for (j = 0; j < q; ++j) lam[act[j] >> 1] += (act[j] & 1) ? -u[j] : u[j];
    *iterations = it;
    *cost = f;
    return status;
}
