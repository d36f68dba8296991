/* Compiled hot path of the plant (Eq. 8): the same feature-tensor form as plant/model.py
 * (SpaceRobotModel.mass_and_velocity_terms and accelerations), over the structural nonzeros of
 * the tensors T_fg that the model precomputes, and the whole RK4 substep loop of one
 * communication step (plant/integrator.py) in one call.
 *
 * The numpy code in plant/model.py is the readable reference; tests/test_kernels.py holds the
 * two together (right-hand side to 1e-12 relative, one step to 1e-13). Everything the kernel
 * needs is data prepared once per parameter set by plant/native.py, so one compiled library
 * serves any number of links and modes.
 *
 *   M(x)    = Re(sum_fg conj(F_f) F_g T_fg) + R                     (R: rotational inertias)
 *             (summed over the pairs f <= g only, since T_gf = T_fg^H)
 *   c(x, v) = (Z + Z^T) v - Re(sum_g u_g dF_g/dx),   Z = Re(sum_fg conj(F_f) F'_g T_fg),
 *             u_g = sum_f conj(F_f) Q_fg,  Q_fg = v^T T_fg v
 *   x''     = M^-1 ([tau; 0] - c - K x - D v)                       (Cholesky)
 *
 * Features F_f = E_a(f) s_f with E_a = exp(i theta_a), theta_a = q_0 + .. + q_a, s_f = 1 for
 * f < n1 and s_f = x_f for the delta features (feature index = coordinate index there).
 * Plain C99, only libm; no vectorization flags, no fused multiply-add (built with
 * -ffp-contract=off), so the results do not depend on the machine that built it.
 */
#include <math.h>
#include <string.h>

#include "kernel_common.h"


typedef struct {
    int N;                   /* coordinates */
    int n1;                  /* rigid coordinates q0..qn */
    int nf;                  /* features */
    int npairs;              /* feature pairs (f, g) with a nonzero T_fg */
    const int *f_angle;      /* nf: the absolute angle index a(f) of each feature */
    const int *pair_f;       /* npairs */
    const int *pair_g;       /* npairs */
    const int *pair_start;   /* npairs + 1: entries of pair p are [pair_start[p], pair_start[p+1]) */
    const int *ij;           /* nnz: i * N + j */
    const double *Tr;        /* nnz: Re T_fg,ij */
    const double *Ti;        /* nnz: Im T_fg,ij */
    const double *R;         /* N * N: rotational inertias (J0, hubs), row-major */
    const double *k_diag;    /* N: stiffness diagonal */
    const double *d_diag;    /* N: modal damping diagonal */
    int has_damping;
    double *work;            /* sr_plant_work_size(N, nf) doubles */
} sr_plant;

SR_EXPORT int sr_plant_work_size(int N, int nf)
{
    return 3 * N + 6 * nf + 2 * nf * nf + 3 * N * N + 12 * N + 16;
}

/* M (N*N, row-major) and c (N) at (x, v). */
static void mass_and_velocity_terms(const sr_plant *P, const double *x, const double *v,
                                    double *M, double *c)
{
    const int N = P->N, n1 = P->n1, nf = P->nf;
    double *cs = P->work;            /* 2 N: cos, sin of theta_a (only n1 used) */
    double *dth = cs + 2 * N;        /* N: theta_a' */
    double *E = dth + N;             /* 2 nf: E of each feature */
    double *F = E + 2 * nf;          /* 2 nf */
    double *Fd = F + 2 * nf;         /* 2 nf: F' */
    double *Q = Fd + 2 * nf;         /* 2 nf nf */
    double *Z = Q + 2 * nf * nf;     /* N N */
    double *vv = Z + N * N;          /* N N */
    double theta = 0.0, rate = 0.0;
    int a, f, g, i, j, p, e;

    for (a = 0; a < n1; a++) {
        theta += x[a];
        rate += v[a];
        cs[2 * a] = cos(theta);
        cs[2 * a + 1] = sin(theta);
        dth[a] = rate;
    }
    for (f = 0; f < nf; f++) {
        const int af = P->f_angle[f];
        const double er = cs[2 * af], ei = cs[2 * af + 1];
        const double s = f < n1 ? 1.0 : x[f];
        const double fr = er * s, fi = ei * s;
        E[2 * f] = er;
        E[2 * f + 1] = ei;
        F[2 * f] = fr;
        F[2 * f + 1] = fi;
        /* F' = i F theta_a' (+ E x_f' for the delta features) */
        Fd[2 * f] = -fi * dth[af];
        Fd[2 * f + 1] = fr * dth[af];
        if (f >= n1) {
            Fd[2 * f] += er * v[f];
            Fd[2 * f + 1] += ei * v[f];
        }
    }
    for (i = 0; i < N; i++)
        for (j = 0; j < N; j++)
            vv[i * N + j] = v[i] * v[j];
    memset(M, 0, sizeof(double) * (size_t)(N * N));
    memset(Z, 0, sizeof(double) * (size_t)(N * N));
    memset(Q, 0, sizeof(double) * (size_t)(2 * nf * nf));

    /* T_gf = T_fg^H, so the pairs f <= g suffice: with A = Re(sum_{f<=g} w_fg T_fg) (w halved
     * on the diagonal f = g, where Re T_ff is symmetric) M = A + A^T + R; the same with
     * d/dt w_fg = conj(F'_f) F_g + conj(F_f) F'_g gives Mdot = Z + Z^T. Q_gf = conj(Q_fg). */
    for (p = 0; p < P->npairs; p++) {
        const int pf = P->pair_f[p], pg = P->pair_g[p];
        const double ffr = F[2 * pf], ffi = F[2 * pf + 1], fgr = F[2 * pg], fgi = F[2 * pg + 1];
        const double dfr = Fd[2 * pf], dfi = Fd[2 * pf + 1], dgr = Fd[2 * pg], dgi = Fd[2 * pg + 1];
        const double half = pf == pg ? 0.5 : 1.0;
        /* w = conj(F_f) F_g, wd = conj(F'_f) F_g + conj(F_f) F'_g */
        const double wr = half * (ffr * fgr + ffi * fgi);
        const double wi = half * (ffr * fgi - ffi * fgr);
        const double wdr = half * ((dfr * fgr + dfi * fgi) + (ffr * dgr + ffi * dgi));
        const double wdi = half * ((dfr * fgi - dfi * fgr) + (ffr * dgi - ffi * dgr));
        double qr = 0.0, qi = 0.0;
        for (e = P->pair_start[p]; e < P->pair_start[p + 1]; e++) {
            const int k = P->ij[e];
            const double tr = P->Tr[e], ti = P->Ti[e];
            M[k] += wr * tr - wi * ti;
            Z[k] += wdr * tr - wdi * ti;
            qr += tr * vv[k];
            qi += ti * vv[k];
        }
        Q[2 * (pf * nf + pg)] = qr;
        Q[2 * (pf * nf + pg) + 1] = qi;
        if (pf != pg) {
            Q[2 * (pg * nf + pf)] = qr;
            Q[2 * (pg * nf + pf) + 1] = -qi;
        }
    }
    for (i = 0; i < N; i++)
        for (j = 0; j <= i; j++) {
            const double m = M[i * N + j] + M[j * N + i];
            M[i * N + j] = m + P->R[i * N + j];
            M[j * N + i] = m + P->R[j * N + i];
        }

    /* c = (Z + Z^T) v - Re(sum_g u_g dF_g/dx) */
    for (i = 0; i < N; i++) {
        double s = 0.0;
        for (j = 0; j < N; j++)
            s += (Z[i * N + j] + Z[j * N + i]) * v[j];
        c[i] = s;
    }
    for (g = 0; g < nf; g++) {
        double ur = 0.0, ui = 0.0, gi;
        for (f = 0; f < nf; f++) {
            const double qr = Q[2 * (f * nf + g)], qi = Q[2 * (f * nf + g) + 1];
            ur += F[2 * f] * qr + F[2 * f + 1] * qi;
            ui += F[2 * f] * qi - F[2 * f + 1] * qr;
        }
        /* dF_g/dq_m = i F_g for m <= a(g): Re(u i F) = -Im(u F) */
        gi = ur * F[2 * g + 1] + ui * F[2 * g];
        for (a = 0; a <= P->f_angle[g]; a++)
            c[a] += gi;
        /* dF_g/dx_g = E_g for a delta feature */
        if (g >= n1)
            c[g] -= ur * E[2 * g] - ui * E[2 * g + 1];
    }
}

static double *scratch(const sr_plant *P)
{
    /* after the buffers of mass_and_velocity_terms */
    return P->work + 3 * P->N + 6 * P->nf + 2 * P->nf * P->nf + 2 * P->N * P->N;
}

/* M and c at (x, v), for tests. */
SR_EXPORT int sr_plant_mass_c(const sr_plant *P, const double *x, const double *v, double *M, double *c)
{
    mass_and_velocity_terms(P, x, v, M, c);
    return 0;
}

/* The invariants the FMU outputs at y = [x; v], into out[2]: the total energy
 * v'Mv/2 + x'Kx/2 (Eqs. 6-7) and the angular momentum about the centre of mass, (M v)_0 (the
 * momentum conjugate to the base angle: rotating the whole robot changes q0 alone). */
SR_EXPORT int sr_plant_invariants(const sr_plant *P, const double *y, double *out)
{
    const int N = P->N;
    const double *x = y, *v = y + N;
    double *M = scratch(P), *c = M + N * N;
    double kinetic = 0.0, potential = 0.0, p0 = 0.0;
    int i, j;
    mass_and_velocity_terms(P, x, v, M, c);
    for (i = 0; i < N; i++) {
        double p = 0.0;
        for (j = 0; j < N; j++)
            p += M[i * N + j] * v[j];
        if (i == 0)
            p0 = p;
        kinetic += v[i] * p;
        potential += P->k_diag[i] * x[i] * x[i];
    }
    out[0] = 0.5 * kinetic + 0.5 * potential;
    out[1] = p0;
    return 0;
}

static int accelerations(const sr_plant *P, const double *x, const double *v, const double *tau,
                         double *acc, double *M)
{
    const int N = P->N;
    int i;
    mass_and_velocity_terms(P, x, v, M, acc);
    for (i = 0; i < N; i++) {
        acc[i] = -acc[i] - P->k_diag[i] * x[i];
        if (P->has_damping)
            acc[i] -= P->d_diag[i] * v[i];
    }
    for (i = 0; i < P->n1; i++)
        acc[i] += tau[i];
    return sr_cholesky_solve(N, M, acc);
}

/* x'' of Eq. 8 for torques tau; 0, or the failing Cholesky pivot + 1. */
SR_EXPORT int sr_plant_accelerations(const sr_plant *P, const double *x, const double *v,
                                     const double *tau, double *acc)
{
    return accelerations(P, x, v, tau, acc, scratch(P));
}

/* y' = [v; x''] for y = [x; v] */
static int rhs(const sr_plant *P, const double *y, const double *tau, double *dy, double *M)
{
    const int N = P->N;
    memcpy(dy, y + N, sizeof(double) * (size_t)N);
    return accelerations(P, y, y + N, tau, dy + N, M);
}

/* n_sub classical RK4 substeps of dt = h / n_sub with tau held, from y_in to y_out (2N each,
 * may not alias). The arithmetic follows PlantIntegrator.step term by term. Returns 0, or the
 * failing Cholesky pivot + 1 (y_out is then undefined). */
SR_EXPORT int sr_plant_rk4(const sr_plant *P, const double *y_in, const double *tau, double h, int n_sub,
                           double *y_out)
{
    const int n = 2 * P->N;
    double *M = scratch(P);
    double *k1 = M + P->N * P->N, *k2 = k1 + n, *k3 = k2 + n, *k4 = k3 + n, *yt = k4 + n;
    const double dt = h / n_sub, half = 0.5 * dt, sixth = dt / 6.0;
    int s, i, info;
    memcpy(y_out, y_in, sizeof(double) * (size_t)n);
    for (s = 0; s < n_sub; s++) {
        if ((info = rhs(P, y_out, tau, k1, M)) != 0) return info;
        for (i = 0; i < n; i++) yt[i] = y_out[i] + half * k1[i];
        if ((info = rhs(P, yt, tau, k2, M)) != 0) return info;
        for (i = 0; i < n; i++) yt[i] = y_out[i] + half * k2[i];
        if ((info = rhs(P, yt, tau, k3, M)) != 0) return info;
        for (i = 0; i < n; i++) yt[i] = y_out[i] + dt * k3[i];
        if ((info = rhs(P, yt, tau, k4, M)) != 0) return info;
        for (i = 0; i < n; i++)
            y_out[i] = y_out[i] + sixth * (((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i]);
    }
    return 0;
}

/* One communication step of the plant FMU: sr_plant_rk4 from y into `scratch`, then the
 * divergence checks of fmus/plant_fmu.py (|y_i| <= bound_i for every state, NaN failing), and
 * only if all pass y = scratch. Returns 0; the failing Cholesky pivot + 1 (> 0); or -(i + 1)
 * for the first state i beyond its bound (y is then unchanged, scratch holds the new state). */
SR_EXPORT int sr_plant_step(const sr_plant *P, double *y, const double *tau, double h, int n_sub,
                            const double *bound, double *scratch)
{
    const int n = 2 * P->N;
    int i, info = sr_plant_rk4(P, y, tau, h, n_sub, scratch);
    if (info != 0)
        return info;
    for (i = 0; i < n; i++)
        if (!(fabs(scratch[i]) <= bound[i]))
            return -(i + 1);
    memcpy(y, scratch, sizeof(double) * (size_t)n);
    return 0;
}
