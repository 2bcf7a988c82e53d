/* DoublePendulum: the model's data and the interface between the equations (model.c) and the FMI
 * glue (fmi2_glue.c). Value references and the variable table come from the generated variables.h.
 *
 * model.c and fmi2_glue.c are one translation unit: fmi2_glue.c includes model.c, so that the model
 * functions below are static and the fmi2* functions are the only symbols the two files define with
 * external linkage. The sources then link statically into a host beside other FMUs (compiled with
 * -DFMI2_FUNCTION_PREFIX=DoublePendulum_, see fmi2Functions.h) without a clash of helper names. */
#ifndef DP_CONFIG_H
#define DP_CONFIG_H

#include <stddef.h>
#include "variables.h"

/* Everything that defines the model's state: parameters, start values, inputs and the continuous
 * state. Plain doubles only, so that an FMU state is a byte copy of it. */
typedef struct {
    /* physical parameters (SI) */
    double m1, m2, l1, l2, lc1, lc2, I1, I2, Jm1, Jm2, b1, b2, fc1, fc2, g, coulomb_width;
    /* start values, Co-Simulation step and blow-up bound */
    double theta1_0, theta2_0, omega1_0, omega2_0, solver_step, omega_max;
    /* inputs [N m]: the controller's torques and the external disturbance torques; joint i feels
     * tau_i + d_ext_i */
    double tau1, tau2, d_ext1, d_ext2;
    /* continuous state x = [theta1, theta2, omega1, omega2] */
    double x[N_STATES];
} ModelData;

/* Start values of every parameter and input (from the variable table), states from their start values. */
static void model_set_start_values(ModelData *md);

/* Value of variable vr; outputs are computed from the current state and inputs. 0 if vr is unknown. */
static int model_get_real(const ModelData *md, ValueReference vr, double *value);

/* Store value for a parameter or input (range already checked by the glue). 0 if vr cannot be set. */
static int model_set_real(ModelData *md, ValueReference vr, double value);

/* Every parameter and input allowed by the variable table (finite, lower bounds), the state finite; on
 * failure writes a message naming the variable and returns 0. */
static int model_check_values(const ModelData *md, char *msg, size_t len);

/* Checks that involve several parameters; on failure writes a message and returns 0. */
static int model_check_parameters(const ModelData *md, char *msg, size_t len);

/* Checks a state against the blow-up bound (and for NaN / inf); on failure writes a message, returns 0. */
static int model_check_state(const ModelData *md, const double x[N_STATES], char *msg, size_t len);

/* dx = f(x, tau + d_ext): [omega1, omega2, alpha1, alpha2]. */
static void model_derivatives(const ModelData *md, const double x[N_STATES], double dx[N_STATES]);

/* Total energy [J] of state x. */
static double model_energy(const ModelData *md, const double x[N_STATES]);

#endif
