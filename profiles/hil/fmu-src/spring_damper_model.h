/* The example spring-damper's model, shared by its FMI 2.0 (spring_damper.c) and FMI 3.0
 * (spring_damper_fmi3.c) builds: the real variables by value reference, their start values and
 * the force.
 *
 * F_n = k_n_per_mm * x_mm + c_n_s_per_mm * v_mm_s, or NaN once the FMU's time passes nan_after_s
 * when that is >= 0 (to test a controlled unload on a faulty model). */
#ifndef SPRING_DAMPER_MODEL_H
#define SPRING_DAMPER_MODEL_H

#include <math.h>

enum { X_MM, V_MM_S, A_MM_S2, T_S, F_N, K, C, NAN_AFTER_S, N_REALS };

static void spring_damper_start(double real[N_REALS]) {
    for (int i = 0; i < N_REALS; i++) real[i] = 0.0;
    real[K] = 300.0;
    real[NAN_AFTER_S] = -1.0;
}

static double spring_damper_force(const double real[N_REALS], double time_s) {
    if (real[NAN_AFTER_S] >= 0.0 && time_s > real[NAN_AFTER_S]) return NAN;
    return real[K] * real[X_MM] + real[C] * real[V_MM_S];
}

#endif
