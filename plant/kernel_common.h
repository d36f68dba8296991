/* What the compiled kernels (plant/kernel.c, controllers/kernel.c) share: the export macro and
 * a Cholesky solve. Plain C99; included, so each kernel's library stays self-contained. */
#ifndef SR_KERNEL_COMMON_H
#define SR_KERNEL_COMMON_H

#include <math.h>

/* (a native FMU's DLL defines it empty: it exports the FMI functions only, fmus/native_windows.py) */
#if defined(SR_EXPORT)
#elif defined(_WIN32)
#define SR_EXPORT __declspec(dllexport)
#else
#define SR_EXPORT __attribute__((visibility("default")))
#endif

/* Solves A y = b in place for SPD A (N*N row-major, destroyed; the lower triangle is used).
 * Returns 0, or k + 1 if the k-th pivot is not positive (or not a number). */
static int sr_cholesky_solve(int N, double *A, double *b)
{
    int i, j, k;
    for (j = 0; j < N; j++) {
        double s = A[j * N + j];
        for (k = 0; k < j; k++)
            s -= A[j * N + k] * A[j * N + k];
        if (!(s > 0.0))
            return j + 1;
        s = sqrt(s);
        A[j * N + j] = s;
        for (i = j + 1; i < N; i++) {
            double t = A[i * N + j];
            for (k = 0; k < j; k++)
                t -= A[i * N + k] * A[j * N + k];
            A[i * N + j] = t / s;
        }
    }
    for (i = 0; i < N; i++) {
        double t = b[i];
        for (k = 0; k < i; k++)
            t -= A[i * N + k] * b[k];
        b[i] = t / A[i * N + i];
    }
    for (i = N - 1; i >= 0; i--) {
        double t = b[i];
        for (k = i + 1; k < N; k++)
            t -= A[k * N + i] * b[k];
        b[i] = t / A[i * N + i];
    }
    return 0;
}

#endif
