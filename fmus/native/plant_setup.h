/* The plant's set-up in plain C99 (libc, libm), no allocation, no global state: what
 * plant/shapes.py (cantilever roots, mode shapes, shape integrals by Gauss-Legendre) and
 * plant/model.py (SpaceRobotModel.__init__: the rotational inertias, the stiffness and damping
 * diagonals, the feature tensors T_fg) compute once per parameter set, and the structural
 * nonzeros of T_fg (f <= g) that plant/compiled.py packs into plant/kernel.c's sr_plant.
 * tests/test_native_plant_setup.py holds it against the numpy model.
 */
#ifndef SR_NATIVE_PLANT_SETUP_H
#define SR_NATIVE_PLANT_SETUP_H

#include "../../plant/kernel_common.h"   /* SR_EXPORT */

typedef struct {                /* plant/parameters.py PlantParameters, SI units */
    int n_links;
    const int *modes;           /* n_links */
    double l0, m0, J0, k_chi;
    const double *lengths, *rho, *EI, *hub_mass, *hub_inertia;   /* n_links each */
    const double *modal_damping;                                 /* sum(modes) + 1 */
} sr_plant_params;

typedef struct {                /* sizes, from sr_plant_sizes */
    int N;                      /* coordinates [q0..qn, xi, chi] */
    int n1;                     /* n_links + 1 */
    int nf;                     /* features */
    int nb;                     /* shape basis functions, sum(2 + k_i) */
    int max_pairs;              /* nf (nf + 1) / 2 */
    int max_nnz;                /* max_pairs N^2 */
} sr_plant_dims;

typedef struct {                /* outputs: caller-allocated arrays of the sizes given */
    double *S;                  /* nb * nb: Gram matrix of the shape basis (block diagonal) */
    double *m;                  /* nb: first moments */
    double *R;                  /* N * N: rotational inertias */
    double *k_diag, *d_diag;    /* N each */
    double *Tr, *Ti;            /* nf * nf * N * N: the feature tensors T_fg,ij (dense, f, g, i, j) */
    int *f_angle;               /* nf */
    int *pair_f, *pair_g;       /* max_pairs */
    int *pair_start;            /* max_pairs + 1 */
    int *ij;                    /* max_nnz */
    double *nz_r, *nz_i;        /* max_nnz: T_fg,ij at the structural nonzeros */
    double total_mass;
    int npairs, nnz, has_damping;
} sr_plant_setup_out;

/* The first k positive roots of 1 + cos(s) cosh(s) = 0 (plant/shapes.py cantilever_roots). */
SR_EXPORT int sr_cantilever_roots(int k, double *roots);

/* Gauss-Legendre nodes and weights on [-1, 1] (numpy.polynomial.legendre.leggauss). */
SR_EXPORT int sr_leggauss(int order, double *x, double *w);

/* phi_j(X) (derivative 0) or phi_j''(X) (2), j = 1..k, at X[0..count), into out (k x count)
 * (plant/shapes.py mode_shapes). roots: sr_cantilever_roots(k) for a cantilever, else unused. */
SR_EXPORT int sr_mode_shapes(int count, const double *X, double length, int k, int cantilever, int derivative,
                             const double *roots, double *out);

/* 0 and the sizes, or 1 for a bad structure (n_links < 1, a negative mode count). */
SR_EXPORT int sr_plant_sizes(int n_links, const int *modes, sr_plant_dims *d);

/* doubles of `work` sr_plant_setup needs */
SR_EXPORT int sr_plant_setup_work_size(int n_links, const int *modes);

/* Everything of sr_plant_setup_out from the parameters: 0, or 1 for a bad structure, 2 for a
 * non-finite result (parameters beyond the model's range; plant/parameters.py validates them). */
SR_EXPORT int sr_plant_setup(const sr_plant_params *p, sr_plant_setup_out *o, double *work);

#endif
