/* The plant's parameter checks and run settings (plant_checks.h). */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "eigen.h"
#include "plant_checks.h"
#include "pyfmt.h"

typedef struct {             /* a per-link (or per-coordinate) field: values p[0], p[stride], ... */
    const double *p;
    int stride;
} field_view;

typedef struct {             /* the plant's physical parameters, wherever they are stored */
    int n, nflex;
    const int *modes;
    double l0, m0, J0, k_chi;
    field_view lengths, rho, EI, hub_mass, hub_inertia, damping;
} plant_view;

static double at(field_view f, int i) { return f.p[(size_t)i * (size_t)f.stride]; }

static int structure_ok(int n_links, const int *modes)
{
    int i;
    if (n_links < 1 || modes == NULL) return 0;
    for (i = 0; i < n_links; i++)
        if (modes[i] < 0) return 0;
    return 1;
}

static int n_flex(int n_links, const int *modes)
{
    int i, s = 1;
    for (i = 0; i < n_links; i++) s += modes[i];
    return s;
}

SR_EXPORT int sr_plant_coordinate_name(int n_links, const int *modes, int k, char *buf, size_t size)
{
    int i;
    if (!structure_ok(n_links, modes) || k < 0) return 1;
    if (k <= n_links) {
        snprintf(buf, size, "q%d", k);
        return 0;
    }
    k -= n_links + 1;
    for (i = 0; i < n_links; i++) {
        if (k < modes[i]) {
            snprintf(buf, size, "xi%d_%d", i + 1, k + 1);
            return 0;
        }
        k -= modes[i];
    }
    if (k == 0) {
        snprintf(buf, size, "chi");
        return 0;
    }
    return 1;
}

SR_EXPORT int sr_plant_fmu_reals(int n_links, const int *modes)
{
    int N;
    if (!structure_ok(n_links, modes)) return 0;
    N = n_links + 1 + n_flex(n_links, modes);
    return 4 + 5 * n_links + n_flex(n_links, modes) + 2 + 2 * N;
}

SR_EXPORT int sr_plant_fmu_name(int n_links, const int *modes, int k, char *buf, size_t size)
{
    static const char *const scalar[4] = {"l0", "m0", "J0", "k_chi"};
    static const char *const link[5] = {"l", "rho", "EI", "hub_mass", "hub_inertia"};
    char c[32];
    int nf, N;
    if (!structure_ok(n_links, modes) || k < 0) return 1;
    nf = n_flex(n_links, modes);
    N = n_links + 1 + nf;
    if (k < 4) {
        snprintf(buf, size, "%s", scalar[k]);
        return 0;
    }
    k -= 4;
    if (k < 5 * n_links) {
        snprintf(buf, size, "%s%d", link[k % 5], k / 5 + 1);
        return 0;
    }
    k -= 5 * n_links;
    if (k < nf) {
        sr_plant_coordinate_name(n_links, modes, n_links + 1 + k, c, sizeof c);
        snprintf(buf, size, "zeta_%s", c);
        return 0;
    }
    k -= nf;
    if (k < 2) {
        snprintf(buf, size, "%s", k == 0 ? "deflection_limit" : "substep_fraction");
        return 0;
    }
    k -= 2;
    if (k < 2 * N) {
        sr_plant_coordinate_name(n_links, modes, k % N, c, sizeof c);
        snprintf(buf, size, "%s%s_start", k < N ? "" : "d", c);
        return 0;
    }
    return 1;
}

/* "name=repr(v): reason" into msg; returns 1 (a failure) */
static int fail(char *msg, size_t size, const char *name, double v, const char *reason)
{
    char r[64];
    sr_fmt_repr(r, sizeof r, v);
    if (msg && size) snprintf(msg, size, "%s=%s: %s", name, r, reason);
    return 1;
}

/* the FMU name of field f (0 l0, 1 m0, 2 J0, 3 k_chi, 4 lengths, 5 rho, 6 EI, 7 hub_mass,
 * 8 hub_inertia, 9 modal_damping) at index i */
static void field_name(const plant_view *v, int f, int i, char *buf, size_t size)
{
    static const char *const names[9] = {"l0", "m0", "J0", "k_chi", "l", "rho", "EI", "hub_mass", "hub_inertia"};
    char c[32];
    if (f < 4)
        snprintf(buf, size, "%s", names[f]);
    else if (f < 9)
        snprintf(buf, size, "%s%d", names[f], i + 1);
    else {
        sr_plant_coordinate_name(v->n, v->modes, v->n + 1 + i, c, sizeof c);
        snprintf(buf, size, "zeta_%s", c);
    }
}

static int count_of(const plant_view *v, int f) { return f < 4 ? 1 : f < 9 ? v->n : v->nflex; }

static double value_of(const plant_view *v, int f, int i)
{
    switch (f) {
    case 0: return v->l0;
    case 1: return v->m0;
    case 2: return v->J0;
    case 3: return v->k_chi;
    case 4: return at(v->lengths, i);
    case 5: return at(v->rho, i);
    case 6: return at(v->EI, i);
    case 7: return at(v->hub_mass, i);
    case 8: return at(v->hub_inertia, i);
    default: return at(v->damping, i);
    }
}

/* PlantParameters.__post_init__, after the structure (plant/parameters.py) */
static int check_view(const plant_view *v, char *msg, size_t size)
{
    /* check_finite over the dataclass's field order: l0 lengths m0 J0 rho EI k_chi (modes)
     * hub_mass hub_inertia modal_damping */
    static const int finite_order[10] = {0, 4, 1, 2, 5, 6, 3, 7, 8, 9};
    static const int magnitude_order[10] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9};
    static const char at_most[] = "must be at most 1e+12 (plant/parameters.py MAGNITUDE_LIMIT: beyond, the "
                                  "model's matrices overflow)";
    static const char at_least[] = "must be at least 1e-12 (plant/parameters.py MAGNITUDE_LIMIT: below, the "
                                   "model's matrices overflow)";
    const double big = SR_MAGNITUDE_LIMIT, small = 1.0 / SR_MAGNITUDE_LIMIT;
    char name[48];
    int k, f, i;
    for (k = 0; k < 10; k++) {
        f = finite_order[k];
        for (i = 0; i < count_of(v, f); i++)
            if (!isfinite(value_of(v, f, i))) {
                field_name(v, f, i, name, sizeof name);
                return fail(msg, size, name, value_of(v, f, i), "must be finite");
            }
    }
    for (f = 0; f < 7; f++)                       /* l0 m0 J0 k_chi, then lengths rho EI */
        for (i = 0; i < count_of(v, f); i++)
            if (value_of(v, f, i) <= 0) {
                field_name(v, f, i, name, sizeof name);
                return fail(msg, size, name, value_of(v, f, i), "must be > 0");
            }
    for (f = 7; f < 10; f++)                      /* hub_mass hub_inertia modal_damping */
        for (i = 0; i < count_of(v, f); i++)
            if (value_of(v, f, i) < 0) {
                field_name(v, f, i, name, sizeof name);
                return fail(msg, size, name, value_of(v, f, i), "must be >= 0");
            }
    for (k = 0; k < 10; k++) {
        f = magnitude_order[k];
        for (i = 0; i < count_of(v, f); i++) {
            const double x = value_of(v, f, i);
            if (x > big || (0 < x && x < small && f < 7)) {
                field_name(v, f, i, name, sizeof name);
                return fail(msg, size, name, x, x > big ? at_most : at_least);
            }
        }
    }
    return 0;
}

static void view_of(const sr_plant_params *p, plant_view *v_)
{
    plant_view v;
    v.n = p->n_links;
    v.nflex = n_flex(p->n_links, p->modes);
    v.modes = p->modes;
    v.l0 = p->l0; v.m0 = p->m0; v.J0 = p->J0; v.k_chi = p->k_chi;
    v.lengths.p = p->lengths; v.rho.p = p->rho; v.EI.p = p->EI;
    v.hub_mass.p = p->hub_mass; v.hub_inertia.p = p->hub_inertia; v.damping.p = p->modal_damping;
    v.lengths.stride = v.rho.stride = v.EI.stride = v.hub_mass.stride = v.hub_inertia.stride = 1;
    v.damping.stride = 1;
    *v_ = v;
}

SR_EXPORT int sr_plant_params_check(const sr_plant_params *p, char *msg, size_t size)
{
    plant_view v;
    if (msg && size) msg[0] = '\0';
    if (!structure_ok(p->n_links, p->modes)) {
        if (msg && size) snprintf(msg, size, "modes: must be an integer >= 0 per link (at least one link)");
        return 1;
    }
    view_of(p, &v);
    return check_view(&v, msg, size);
}

SR_EXPORT int sr_plant_table_finite(const sr_plant_params *p, unsigned fields, char *msg, size_t size)
{
    static const int scalars[4] = {0, 1, 2, 3}, per_link[5] = {4, 5, 6, 7, 8};
    char name[48];
    plant_view v;
    int k, i;
    if (msg && size) msg[0] = '\0';
    if (!structure_ok(p->n_links, p->modes)) return 0;
    view_of(p, &v);
    for (k = 0; k < 4; k++)                       /* plant/parameters.py plant_table's order */
        if ((fields >> scalars[k] & 1u) && !isfinite(value_of(&v, scalars[k], 0))) {
            field_name(&v, scalars[k], 0, name, sizeof name);
            return fail(msg, size, name, value_of(&v, scalars[k], 0), "must be finite");
        }
    for (i = 0; i < v.n; i++)
        for (k = 0; k < 5; k++)
            if ((fields >> per_link[k] & 1u) && !isfinite(value_of(&v, per_link[k], i))) {
                field_name(&v, per_link[k], i, name, sizeof name);
                return fail(msg, size, name, value_of(&v, per_link[k], i), "must be finite");
            }
    if (fields >> 9 & 1u)
        for (i = 0; i < v.nflex; i++)
            if (!isfinite(value_of(&v, 9, i))) {
                field_name(&v, 9, i, name, sizeof name);
                return fail(msg, size, name, value_of(&v, 9, i), "must be finite");
            }
    return 0;
}

SR_EXPORT int sr_plant_fmu_check(int n_links, const int *modes, const double *values, char *msg, size_t size)
{
    char name[48];
    plant_view v;
    int k, count, n = n_links, nf;
    double fraction, limit;
    if (msg && size) msg[0] = '\0';
    if (!structure_ok(n_links, modes)) {
        if (msg && size) snprintf(msg, size, "modes: must be an integer >= 0 per link (at least one link)");
        return 1;
    }
    count = sr_plant_fmu_reals(n_links, modes);
    for (k = 0; k < count; k++)                   /* fmus/base.py _check_parameters_finite */
        if (!isfinite(values[k])) {
            sr_plant_fmu_name(n_links, modes, k, name, sizeof name);
            return fail(msg, size, name, values[k], "must be finite");
        }
    nf = n_flex(n_links, modes);
    v.n = n;
    v.nflex = nf;
    v.modes = modes;
    v.l0 = values[0]; v.m0 = values[1]; v.J0 = values[2]; v.k_chi = values[3];
    v.lengths.p = values + 4; v.rho.p = values + 5; v.EI.p = values + 6;
    v.hub_mass.p = values + 7; v.hub_inertia.p = values + 8;
    v.lengths.stride = v.rho.stride = v.EI.stride = v.hub_mass.stride = v.hub_inertia.stride = 5;
    v.damping.p = values + 4 + 5 * n;
    v.damping.stride = 1;
    if (check_view(&v, msg, size)) return 1;
    limit = values[4 + 5 * n + nf];               /* PlantSetup.__post_init__ */
    fraction = values[4 + 5 * n + nf + 1];
    if (!(0.0 < fraction && fraction <= 1.0))
        return fail(msg, size, "substep_fraction", fraction, "must be in (0, 1]");
    if (!(limit > 0))
        return fail(msg, size, "deflection_limit", limit, "must be > 0");
    return 0;
}

SR_EXPORT int sr_plant_fmu_store_size(int n_links, const int *modes)
{
    return structure_ok(n_links, modes) ? 5 * n_links + n_flex(n_links, modes) : 0;
}

SR_EXPORT int sr_plant_fmu_params(int n_links, const int *modes, const double *values, sr_plant_params *p,
                                  double *store)
{
    int i, j, nf;
    if (!structure_ok(n_links, modes)) return 1;
    nf = n_flex(n_links, modes);
    p->n_links = n_links;
    p->modes = modes;
    p->l0 = values[0]; p->m0 = values[1]; p->J0 = values[2]; p->k_chi = values[3];
    for (j = 0; j < 5; j++)
        for (i = 0; i < n_links; i++)
            store[j * n_links + i] = values[4 + 5 * i + j];
    for (i = 0; i < nf; i++)
        store[5 * n_links + i] = values[4 + 5 * n_links + i];
    p->lengths = store;
    p->rho = store + n_links;
    p->EI = store + 2 * n_links;
    p->hub_mass = store + 3 * n_links;
    p->hub_inertia = store + 4 * n_links;
    p->modal_damping = store + 5 * n_links;
    return 0;
}

SR_EXPORT int sr_plant_omega_work_size(int N) { return N > 0 ? N * N + N + sr_gen_sym_eig_work_size(N) : 0; }

SR_EXPORT int sr_plant_omega_max(int N, const double *M, const double *k_diag, double *omega_max, double *work)
{
    double *K = work, *lam = work + N * N, top;
    int i, code;
    if (N < 1) return SR_EIG_BAD_INPUT;
    memset(K, 0, sizeof(double) * (size_t)N * (size_t)N);
    for (i = 0; i < N; i++) K[i * N + i] = k_diag[i];
    code = sr_gen_sym_eigvals(N, K, M, lam, lam + N);
    if (code != SR_EIG_OK) return code;
    top = lam[N - 1] > 0.0 ? sqrt(lam[N - 1]) : 0.0;      /* sqrt(clip(lambda, 0)), the largest */
    *omega_max = SR_FREQUENCY_MARGIN * (top > 1.0 ? top : 1.0);   /* rigid-only models: 1 rad/s */
    return SR_EIG_OK;
}

SR_EXPORT int sr_plant_rate_check(double omega_max, double substep_fraction, char *msg, size_t size)
{
    const double rate = omega_max / substep_fraction;
    char reason[400], r[64], w[64], margin[64], limit[64];
    if (msg && size) msg[0] = '\0';
    if (rate <= SR_MAX_SUBSTEP_RATE) return 0;
    sr_fmt_g(r, sizeof r, rate, 3);
    sr_fmt_g(w, sizeof w, omega_max / SR_FREQUENCY_MARGIN, 4);
    sr_fmt_g(margin, sizeof margin, SR_FREQUENCY_MARGIN, 6);
    sr_fmt_g(limit, sizeof limit, SR_MAX_SUBSTEP_RATE, 6);
    snprintf(reason, sizeof reason, "needs %s RK4 substeps per simulated second (top natural frequency %s rad/s x "
             "margin %s), more than the limit %s (plant/setup.py MAX_SUBSTEP_RATE)", r, w, margin, limit);
    return fail(msg, size, "substep_fraction", substep_fraction, reason);
}

SR_EXPORT int sr_plant_substeps(double h, double h_max, int *n, char *msg, size_t size)
{
    const double c = ceil(h / h_max - 1e-9);
    char hr[64], hm[64], count[400];
    if (msg && size) msg[0] = '\0';
    if (c <= (double)SR_MAX_SUBSTEPS) {
        *n = c < 1.0 ? 1 : (int)c;
        return 0;
    }
    sr_fmt_repr(hr, sizeof hr, h);
    sr_fmt_g(hm, sizeof hm, h_max, 3);
    if (isfinite(c)) {
        snprintf(count, sizeof count, "%.0f", c);     /* the exact integer, as Python prints an int */
        sr_fmt_normalize(count);
    } else
        snprintf(count, sizeof count, "%s", "inf");
    if (msg && size)
        snprintf(msg, size, "communication step %s needs %s RK4 substeps of %s s (substep_fraction), more than the "
                 "kernel's %d: use a smaller step", hr, count, hm, SR_MAX_SUBSTEPS);
    return 1;
}

SR_EXPORT int sr_plant_bounds(int n_links, const int *modes, double deflection_limit, double l0,
                              const double *lengths, double *deflection_bound, double *state_bound)
{
    int i, j, k = 0, N, nq = n_links + 1;
    if (!structure_ok(n_links, modes)) return 1;
    N = nq + n_flex(n_links, modes);
    for (i = 0; i < n_links; i++)
        for (j = 0; j < modes[i]; j++)
            deflection_bound[k++] = deflection_limit * lengths[i];
    deflection_bound[k] = deflection_limit * l0;
    for (i = 0; i < 2 * N; i++) state_bound[i] = SR_DIVERGENCE_LIMIT;
    for (i = nq; i < N; i++) {
        const double b = deflection_bound[i - nq];
        state_bound[i] = b < SR_DIVERGENCE_LIMIT ? b : SR_DIVERGENCE_LIMIT;
    }
    return 0;
}

SR_EXPORT int sr_py_repr(double v, char *buf, size_t size) { return sr_fmt_repr(buf, size, v); }
SR_EXPORT int sr_py_g(double v, int prec, char *buf, size_t size) { return sr_fmt_g(buf, size, v, prec); }
