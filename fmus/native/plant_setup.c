/* The plant's set-up (plant_setup.h): shape integrals, rotational inertias, stiffness and
 * damping, the feature tensors and their structural nonzeros, term by term as plant/shapes.py
 * and plant/model.py compute them. */
#include <math.h>
#include <string.h>

#include "../../plant/kernel_common.h"
#include "plant_setup.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

static double cantilever_f(double s) { return cos(s) + 1.0 / cosh(s); }

SR_EXPORT int sr_cantilever_roots(int k, double *roots)
{
    int j;
    for (j = 1; j <= k; j++) {       /* bisection to the last bit in guess -+ 0.5 */
        const double guess = (2 * j - 1) * M_PI / 2;
        double a = guess - 0.5, b = guess + 0.5, fa = cantilever_f(a);
        int it;
        for (it = 0; it < 200; it++) {
            const double mid = 0.5 * (a + b), fm = cantilever_f(mid);
            if (mid <= a || mid >= b) break;
            if (fm == 0.0) { a = b = mid; break; }
            if ((fm < 0.0) == (fa < 0.0)) { a = mid; fa = fm; } else b = mid;
        }
        roots[j - 1] = fabs(cantilever_f(a)) <= fabs(cantilever_f(b)) ? a : b;
    }
    return 0;
}

/* P_n(x) and P_n'(x) by the three-term recurrence */
static void legendre(int n, double x, double *p, double *dp)
{
    double p0 = 1.0, p1 = x;
    int k;
    if (n == 0) { *p = 1.0; *dp = 0.0; return; }
    for (k = 2; k <= n; k++) {
        const double p2 = ((2 * k - 1) * x * p1 - (k - 1) * p0) / k;
        p0 = p1;
        p1 = p2;
    }
    *p = p1;
    *dp = n * (x * p1 - p0) / (x * x - 1.0);
}

SR_EXPORT int sr_leggauss(int n, double *x, double *w)
{
    int i, it;
    double sum = 0.0;
    if (n < 1) return 1;
    for (i = 0; i < n; i++) {        /* node i descending from the largest; stored ascending */
        double z = cos(M_PI * (i + 0.75) / (n + 0.5)), p, dp;
        for (it = 0; it < 100; it++) {
            double dz;
            legendre(n, z, &p, &dp);
            dz = p / dp;
            z -= dz;
            if (fabs(dz) <= 1e-17 * (1.0 + fabs(z))) break;
        }
        legendre(n, z, &p, &dp);
        x[n - 1 - i] = z;
        w[n - 1 - i] = 2.0 / ((1.0 - z * z) * dp * dp);
    }
    for (i = 0; i < n / 2; i++) {    /* symmetric, as numpy makes them */
        const double xs = 0.5 * (x[n - 1 - i] - x[i]), ws = 0.5 * (w[i] + w[n - 1 - i]);
        x[i] = -xs;
        x[n - 1 - i] = xs;
        w[i] = w[n - 1 - i] = ws;
    }
    if (n & 1) x[n / 2] = 0.0;
    for (i = 0; i < n; i++) sum += w[i];
    for (i = 0; i < n; i++) w[i] *= 2.0 / sum;
    return 0;
}

SR_EXPORT int sr_mode_shapes(int count, const double *X, double length, int k, int cantilever, int derivative,
                             const double *roots, double *out)
{
    int j, q;
    if (derivative != 0 && derivative != 2) return 1;
    for (j = 0; j < k; j++) {
        if (cantilever) {
            const double s = roots[j], b = s / length, denom = sinh(s) + sin(s);
            const double C = (cosh(s) + cos(s)) / denom;
            const double one_minus_C = (-exp(-s) + sin(s) - cos(s)) / denom, one_plus_C = 1.0 + C;
            for (q = 0; q < count; q++) {
                const double y = b * X[q];
                const double hyp = 0.5 * (one_minus_C * exp(y) + one_plus_C * exp(-y));
                out[j * count + q] = derivative == 0 ? hyp - cos(y) + C * sin(y)
                                                     : (b * b) * (hyp + cos(y) - C * sin(y));
            }
        } else {
            const double wj = (j + 1) * M_PI / length;
            for (q = 0; q < count; q++)
                out[j * count + q] = derivative == 0 ? sin(wj * X[q]) : -(wj * wj) * sin(wj * X[q]);
        }
    }
    return 0;
}

SR_EXPORT int sr_plant_sizes(int n_links, const int *modes, sr_plant_dims *d)
{
    int i, nxi = 0;
    if (n_links < 1) return 1;
    for (i = 0; i < n_links; i++) {
        if (modes[i] < 0) return 1;
        nxi += modes[i];
    }
    d->n1 = n_links + 1;
    d->N = d->n1 + nxi + 1;
    d->nf = d->n1 + nxi + 1;
    d->nb = 2 * n_links + nxi;
    d->max_pairs = d->nf * (d->nf + 1) / 2;
    d->max_nnz = d->max_pairs * d->N * d->N;
    return 0;
}

static int gauss_order(int k) { return 12 * k + 16 > 64 ? 12 * k + 16 : 64; }

SR_EXPORT int sr_plant_setup_work_size(int n_links, const int *modes)
{
    sr_plant_dims d;
    int i, kmax = 0, order;
    if (sr_plant_sizes(n_links, modes, &d)) return 0;
    for (i = 0; i < n_links; i++)
        if (modes[i] > kmax) kmax = modes[i];
    order = gauss_order(kmax);
    return 4 * order + (2 * kmax + 2) * order + kmax + 4 * d.nf * d.nb * d.N + 2 * d.nf * d.N + d.N * d.N + 16;
}

/* gram, moment and stiffness diagonal of one link (shapes.py LinkShapes) into S (block at r),
 * m and kd (its k entries); work: 4 order + (2k + 2) order + k doubles */
static void link_shapes(double length, double rho, double EI, int k, int cantilever, double hub_mass,
                        int nb, int r, double *S, double *m, double *kd, double *work)
{
    const int order = gauss_order(k), nbl = 2 + k;
    double *xg = work, *wg = xg + order, *X = wg + order, *w = X + order;
    double *f = w + order, *d2 = f + nbl * order, *roots = d2 + k * order;
    int a, b, q;
    sr_leggauss(order, xg, wg);
    for (q = 0; q < order; q++) {
        X[q] = 0.5 * length * (xg[q] + 1.0);
        w[q] = 0.5 * length * wg[q];
        f[q] = 1.0;
        f[order + q] = X[q];
    }
    if (cantilever) sr_cantilever_roots(k, roots);
    sr_mode_shapes(order, X, length, k, cantilever, 0, roots, f + 2 * order);
    sr_mode_shapes(order, X, length, k, cantilever, 2, roots, d2);
    for (a = 0; a < nbl; a++) {
        double s = 0.0;
        for (b = 0; b < nbl; b++) {
            double g = 0.0;
            for (q = 0; q < order; q++)
                g += (f[a * order + q] * w[q]) * f[b * order + q];
            S[(r + a) * nb + r + b] = rho * g;
        }
        for (q = 0; q < order; q++)
            s += f[a * order + q] * w[q];
        m[r + a] = rho * s;
    }
    S[r * nb + r] += hub_mass;
    m[r] += hub_mass;
    for (a = 0; a < k; a++) {
        double g = 0.0;
        for (q = 0; q < order; q++)
            g += (d2[a * order + q] * w[q]) * d2[a * order + q];
        kd[a] = EI * g;
    }
}

SR_EXPORT int sr_plant_setup(const sr_plant_params *p, sr_plant_setup_out *o, double *work)
{
    sr_plant_dims d;
    int N, n1, nf, nb, n, i, j, a, b, f, g, r, col, ixi, kmax = 0;
    double *Ar, *Ai, *SAr, *SAi, *mAr, *mAi, *M0, *lw;
    if (sr_plant_sizes(p->n_links, p->modes, &d)) return 1;
    N = d.N; n1 = d.n1; nf = d.nf; nb = d.nb; n = p->n_links;
    for (i = 0; i < n; i++)
        if (p->modes[i] > kmax) kmax = p->modes[i];
    Ar = work; Ai = Ar + nf * nb * N; SAr = Ai + nf * nb * N; SAi = SAr + nf * nb * N;
    mAr = SAi + nf * nb * N; mAi = mAr + nf * N; M0 = mAi + nf * N; lw = M0 + N * N;

    /* shape integrals, block diagonal S, m; stiffness diagonal */
    memset(o->S, 0, sizeof(double) * (size_t)(nb * nb));
    memset(o->k_diag, 0, sizeof(double) * (size_t)N);
    r = 0;
    ixi = n1;
    o->total_mass = p->m0;
    for (i = 0; i < n; i++) {
        const int k = p->modes[i];
        link_shapes(p->lengths[i], p->rho[i], p->EI[i], k, i == n - 1, p->hub_mass[i], nb, r, o->S, o->m,
                    o->k_diag + ixi, lw);
        o->total_mass += o->m[r];
        r += 2 + k;
        ixi += k;
    }
    o->k_diag[N - 1] = p->k_chi;

    /* rotational inertias: J0 on q0, hub i on theta_i = q0 + .. + qi */
    memset(o->R, 0, sizeof(double) * (size_t)(N * N));
    o->R[0] = p->J0;
    for (i = 1; i <= n; i++)
        for (a = 0; a <= i; a++)
            for (b = 0; b <= i; b++)
                o->R[a * N + b] += p->hub_inertia[i - 1];

    /* features F = [E_0 .. E_n, xi E_(link), chi E_0] and the constant A_f with C(x) = sum F_f A_f */
    for (f = 0; f <= n; f++) o->f_angle[f] = f;
    memset(Ar, 0, sizeof(double) * (size_t)(nf * nb * N));
    memset(Ai, 0, sizeof(double) * (size_t)(nf * nb * N));
#define AIDX(f_, b_, j_) (((f_) * nb + (b_)) * N + (j_))
    {
        const int f_chi = nf - 1, chi = N - 1;
        int row = 0, rphi = 0;
        o->f_angle[f_chi] = 0;
        for (i = 1; i <= n; i++) {
            const int r1 = row, rx = row + 1, k = p->modes[i - 1];
            int m_, jj;
            for (m_ = 0; m_ < i; m_++) {
                for (jj = m_; jj < i; jj++)      /* C[1_i, q_m] = i sum_{m<=j<i} L_j E_j */
                    Ai[AIDX(jj, r1, m_)] += jj == 0 ? p->l0 : p->lengths[jj - 1];
                if (m_ == 0)
                    Ai[AIDX(f_chi, r1, 0)] += 1.0;
            }
            Ar[AIDX(0, r1, chi)] += 1.0;
            for (m_ = 0; m_ <= i; m_++)
                Ai[AIDX(i, rx, m_)] += 1.0;
            for (jj = 0; jj < k; jj++, rphi++) {
                const int prow = row + 2 + jj, fcol = n1 + rphi, ff = n + 1 + rphi;
                o->f_angle[ff] = i;
                for (m_ = 0; m_ <= i; m_++)
                    Ar[AIDX(ff, prow, m_)] += -1.0;
                Ai[AIDX(i, prow, fcol)] += 1.0;
            }
            row += 2 + k;
        }
    }
    /* mA = m^T A_f, SA = S A_g */
    for (f = 0; f < nf; f++)
        for (j = 0; j < N; j++) {
            double sr = 0.0, si = 0.0;
            for (b = 0; b < nb; b++) {
                sr += o->m[b] * Ar[AIDX(f, b, j)];
                si += o->m[b] * Ai[AIDX(f, b, j)];
            }
            mAr[f * N + j] = sr;
            mAi[f * N + j] = si;
            for (a = 0; a < nb; a++) {
                double tr = 0.0, ti = 0.0;
                for (b = 0; b < nb; b++) {
                    tr += o->S[a * nb + b] * Ar[AIDX(f, b, j)];
                    ti += o->S[a * nb + b] * Ai[AIDX(f, b, j)];
                }
                SAr[AIDX(f, a, j)] = tr;
                SAi[AIDX(f, a, j)] = ti;
            }
        }
    /* T_fg,ij = sum_a conj(A_f,ai) SA_g,aj - conj(mA_f,i) mA_g,j / M_tot */
    for (f = 0; f < nf; f++)
        for (g = 0; g < nf; g++)
            for (i = 0; i < N; i++)
                for (j = 0; j < N; j++) {
                    double tr = 0.0, ti = 0.0;
                    const double ur = mAr[f * N + i], ui = -mAi[f * N + i];
                    const double vr = mAr[g * N + j], vi = mAi[g * N + j];
                    const size_t e = (((size_t)f * nf + g) * N + i) * N + j;
                    for (a = 0; a < nb; a++) {
                        const double xr = Ar[AIDX(f, a, i)], xi = -Ai[AIDX(f, a, i)];
                        const double yr = SAr[AIDX(g, a, j)], yi = SAi[AIDX(g, a, j)];
                        tr += xr * yr - xi * yi;
                        ti += xr * yi + xi * yr;
                    }
                    o->Tr[e] = tr - (ur * vr - ui * vi) / o->total_mass;
                    o->Ti[e] = ti - (ur * vi + ui * vr) / o->total_mass;
                }
#undef AIDX
    /* structural nonzeros, pairs f <= g (plant/compiled.py CompiledPlant) */
    o->npairs = 0;
    o->nnz = 0;
    o->pair_start[0] = 0;
    for (f = 0; f < nf; f++)
        for (g = f; g < nf; g++) {
            const int before = o->nnz;
            for (col = 0; col < N * N; col++) {
                const size_t e = ((size_t)f * nf + g) * N * N + col;
                if (o->Tr[e] != 0.0 || o->Ti[e] != 0.0) {
                    o->ij[o->nnz] = col;
                    o->nz_r[o->nnz] = o->Tr[e];
                    o->nz_i[o->nnz] = o->Ti[e];
                    o->nnz++;
                }
            }
            if (o->nnz > before) {
                o->pair_f[o->npairs] = f;
                o->pair_g[o->npairs] = g;
                o->npairs++;
                o->pair_start[o->npairs] = o->nnz;
            }
        }
    /* modal damping 2 zeta sqrt(K_jj M0_jj), M0 = M(0) = sum_{f,g < n1} Re T_fg + R */
    for (i = 0; i < N; i++)
        for (j = 0; j < N; j++) {
            double s = 0.0;
            for (f = 0; f < n1; f++)
                for (g = 0; g < n1; g++)
                    s += o->Tr[(((size_t)f * nf + g) * N + i) * N + j];
            M0[i * N + j] = s + o->R[i * N + j];
        }
    o->has_damping = 0;
    for (i = 0; i < N; i++) {
        o->d_diag[i] = i < n1 ? 0.0 : 2.0 * p->modal_damping[i - n1] * sqrt(o->k_diag[i] * M0[i * N + i]);
        if (o->d_diag[i] != 0.0) o->has_damping = 1;
    }
    for (i = 0; i < nb * nb; i++)
        if (!isfinite(o->S[i])) return 2;
    for (i = 0; i < N; i++)
        if (!isfinite(o->k_diag[i]) || !isfinite(o->d_diag[i])) return 2;
    for (i = 0; i < o->nnz; i++)
        if (!isfinite(o->nz_r[i]) || !isfinite(o->nz_i[i])) return 2;
    (void)kmax;
    return 0;
}
