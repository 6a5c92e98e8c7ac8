/* frictwin runtime: the integrators that advance the continuous states over a communication
 * step. Same operations in the same order as components/core/stepper.py. */
#include "fw_runtime.h"

#include <math.h>

#define M (inst->model)
#define MAX_SUBSTEPS 1000000L

/* Where the clip to [0.2, 5] or the comparison with 1 decides the step-size factor
 * 0.9 err^-0.2, it is not computed: no pow, and the same result whatever pow's last bit
 * (0.9 * 1.88e-4^-0.2 = 5.0051, 0.9 * 0.59^-0.2 = 1.00017, 0.9 * 1900^-0.2 = 0.19883). */
#define ERR_FAC_MAX 1.88e-4 /* err <= this: factor 5 */
#define ERR_FAC_ONE 0.59   /* err <= this: factor > 1 */
#define ERR_FAC_MIN 1900.0 /* err >= this (or not finite): factor 0.2 */

/* the step size to try next after an accepted step of hh (hp was proposed) */
static double next_proposal(double err, double hh, double hp, int last) {
    double fac;
    if (last && hh < hp && err <= ERR_FAC_ONE) return hp; /* fac >= 1: hp kept */
    fac = err <= ERR_FAC_MAX ? 5.0 : fmin(5.0, fmax(0.2, 0.9 * pow(err, -0.2)));
    if (!last || hh >= hp) return hh * fac;
    if (fac < 1.0) return fmin(hp, hh * fac);
    return hp;
}

/* Dormand-Prince 5(4) with local error control, from s = 0 to s = H. Same operations in
 * the same order as components/core/stepper.py. Returns 0 on success. */
int fw_dopri5(FwInstance *inst, double t0, double H, double *x) {
    const size_t n = M->n_states;
    double *w = inst->work;
    double *k1 = w, *k2 = w + n, *k3 = w + 2 * n, *k4 = w + 3 * n, *k5 = w + 4 * n;
    double *k6 = w + 5 * n, *k7 = w + 6 * n, *y = w + 7 * n, *y5 = w + 8 * n;
    /* the importer's tolerance (or the default), but never looser than max_tolerance */
    const double tol = M->vr_max_tolerance >= 0 ? fmin(inst->v[M->slot_tolerance], inst->v[M->vr_max_tolerance])
                                                : inst->v[M->slot_tolerance];
    double hp = inst->v[M->slot_hprop];
    double s = 0.0;
    long count = 0;
    size_t i;
    if (!(hp > 0.0)) hp = H;
    M->derivatives(inst->v, t0, 0.0, x, k1);
    while (s < H) {
        double hh = hp, err = 0.0, fac;
        int last = 0;
        if (++count > MAX_SUBSTEPS) return 1;
        if (s + 1.01 * hh >= H) {
            hh = H - s;
            last = 1;
        }
        for (i = 0; i < n; i++) y[i] = x[i] + hh * ((1.0 / 5.0) * k1[i]);
        M->derivatives(inst->v, t0, s + (1.0 / 5.0) * hh, y, k2);
        for (i = 0; i < n; i++) y[i] = x[i] + hh * ((3.0 / 40.0) * k1[i] + (9.0 / 40.0) * k2[i]);
        M->derivatives(inst->v, t0, s + (3.0 / 10.0) * hh, y, k3);
        for (i = 0; i < n; i++)
            y[i] = x[i] + hh * ((44.0 / 45.0) * k1[i] + (-56.0 / 15.0) * k2[i] + (32.0 / 9.0) * k3[i]);
        M->derivatives(inst->v, t0, s + (4.0 / 5.0) * hh, y, k4);
        for (i = 0; i < n; i++)
            y[i] = x[i] + hh * ((19372.0 / 6561.0) * k1[i] + (-25360.0 / 2187.0) * k2[i] +
                                (64448.0 / 6561.0) * k3[i] + (-212.0 / 729.0) * k4[i]);
        M->derivatives(inst->v, t0, s + (8.0 / 9.0) * hh, y, k5);
        for (i = 0; i < n; i++)
            y[i] = x[i] + hh * ((9017.0 / 3168.0) * k1[i] + (-355.0 / 33.0) * k2[i] +
                                (46732.0 / 5247.0) * k3[i] + (49.0 / 176.0) * k4[i] +
                                (-5103.0 / 18656.0) * k5[i]);
        M->derivatives(inst->v, t0, s + hh, y, k6);
        for (i = 0; i < n; i++)
            y5[i] = x[i] + hh * ((35.0 / 384.0) * k1[i] + (500.0 / 1113.0) * k3[i] +
                                 (125.0 / 192.0) * k4[i] + (-2187.0 / 6784.0) * k5[i] +
                                 (11.0 / 84.0) * k6[i]);
        M->derivatives(inst->v, t0, s + hh, y5, k7);
        for (i = 0; i < n; i++) {
            double e = hh * ((71.0 / 57600.0) * k1[i] + (-71.0 / 16695.0) * k3[i] +
                             (71.0 / 1920.0) * k4[i] + (-17253.0 / 339200.0) * k5[i] +
                             (22.0 / 525.0) * k6[i] + (-1.0 / 40.0) * k7[i]);
            double sc = tol + tol * fmax(fabs(x[i]), fabs(y5[i]));
            err += (e / sc) * (e / sc);
        }
        err = sqrt(err / (double)n);
        if (err <= 1.0) {
            hp = next_proposal(err, hh, hp, last);
            s = last ? H : s + hh;
            for (i = 0; i < n; i++) {
                x[i] = y5[i];
                k1[i] = k7[i];
            }
        } else {
            fac = err < ERR_FAC_MIN ? fmax(0.2, 0.9 * pow(err, -0.2)) : 0.2; /* NaN: 0.2 */
            hp = hh * fac;
            if (hp < 1e-14 * H) return 2;
        }
    }
    inst->v[M->slot_hprop] = hp;
    return 0;
}

int fw_euler(FwInstance *inst, double t0, double H, double *x) {
    const size_t n = M->n_states;
    double *dx = inst->work;
    size_t i;
    M->derivatives(inst->v, t0, 0.0, x, dx);
    for (i = 0; i < n; i++) x[i] = x[i] + H * dx[i];
    return 0;
}
