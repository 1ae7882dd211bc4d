/* The planar drive's aim (models/drive_aim.py) compiled: the same operations in the same
 * order, so the two write the same bits (tests/twin/test_compiled_aim.py). Before each
 * physics step every module's forward tendon gets (cos h, sin h) and its lateral one
 * (-sin h, cos h), each dotted with its two slides' world axes, h = h0 + q its heading
 * from its hinge angle q. */
#include <math.h>
#include <stdint.h>

#include "portable_math.h"

#define AIM_API __attribute__((visibility("default")))
#define AIM_MAX_ANGLE_RAD 1.0e5 /* models/portable_math.py MAX_ANGLE_RAD */

/* -1 when every module was aimed; else the first module whose hinge angle lies past
 * +-1e5 rad (nothing written then; NaN is aimed, as NaN). */
AIM_API int64_t aim_write(int64_t n, const double *qpos, const int64_t *yaw_qpos,
                          const double *cos0, const double *sin0, const double *axes,
                          const int64_t *wrap, double *wrap_prm) {
    for (int64_t m = 0; m < n; ++m)
        if (fabs(qpos[yaw_qpos[m]]) > AIM_MAX_ANGLE_RAD) return m;
    for (int64_t m = 0; m < n; ++m) {
        double sin_q, cos_q;
        pm_sin_cos(qpos[yaw_qpos[m]], &sin_q, &cos_q);
        double c = cos0[m] * cos_q - sin0[m] * sin_q;
        double s = sin0[m] * cos_q + cos0[m] * sin_q;
        const double *a = axes + 4 * m;
        const int64_t *w = wrap + 4 * m;
        wrap_prm[w[0]] = a[0] * c + a[1] * s;
        wrap_prm[w[1]] = a[2] * c + a[3] * s;
        wrap_prm[w[2]] = a[0] * -s + a[1] * c;
        wrap_prm[w[3]] = a[2] * -s + a[3] * c;
    }
    return -1;
}

/* Each module's heading, atan2 of its body's x axis (twin/world.py
 * World.module_heading_rad: portable_math's atan2_array, the same bits). */
AIM_API void aim_headings(int64_t n, const double *xmat, const int64_t *bodies, double *out) {
    for (int64_t m = 0; m < n; ++m) {
        const double *r = xmat + 9 * bodies[m];
        out[m] = pm_atan2(r[3], r[0]);
    }
}
