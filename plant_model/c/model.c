/* DoublePendulum: equations, start values and get/set switches. No FMI glue here.
 *
 *   J(theta) alpha + c(theta, omega) + g(theta) + f(omega) = tau + d_ext    (Bando & Hori eqs. 5, 6)
 *
 * d_ext is the external disturbance torque (inputs d_ext1, d_ext2, default 0): joint i feels
 * tau_i + d_ext_i, so a DOB that knows tau_i sees -d_ext_i in d_i = tau_i - Jn_i alpha_i.
 *
 * theta1 absolute from the downward vertical, theta2 relative to link 1. See plant_model/reference.py
 * for the formulas; this file does the same arithmetic in the same order.
 *
 * fmi2_glue.c includes this file (with DP_MODEL_IN_GLUE defined) so that every function here is
 * static (see config.h). Compiled on its own, as buildDescription.xml lists it, it defines nothing. */
#ifndef DP_MODEL_IN_GLUE
/* ISO C wants a declaration in every translation unit; this one defines no symbol. */
typedef int dp_model_c_is_compiled_as_part_of_fmi2_glue_c;
#else

#include <math.h>
#include <stdio.h>
#include "config.h"

static void model_set_start_values(ModelData *md) {
    for (int vr = 0; vr < N_VARIABLES; vr++) {
        VariableKind kind = VARIABLE_INFO[vr].kind;
        if (kind == KIND_PARAMETER || kind == KIND_INPUT)
            model_set_real(md, (ValueReference)vr, VARIABLE_INFO[vr].start);
    }
}

/* Inertia matrix J(theta2) from cos(theta2): j11, j12 (= j21), j22 [kg m^2]. */
static void mass_matrix(const ModelData *md, double c2, double *j11, double *j12, double *j22) {
    const double h = md->m2 * md->l1 * md->lc2;
    *j12 = md->I2 + md->m2 * md->lc2 * md->lc2 + h * c2;
    *j11 = md->Jm1 + md->I1 + md->m1 * md->lc1 * md->lc1 + md->I2
         + md->m2 * (md->l1 * md->l1 + md->lc2 * md->lc2) + 2.0 * h * c2;
    *j22 = md->Jm2 + md->I2 + md->m2 * md->lc2 * md->lc2;
}

/* The hot path (4 calls per RK4 step): two sin/cos pairs, sin(theta1 + theta2) by the addition
 * theorem, and tanh only where there is Coulomb friction. */
static void model_derivatives(const ModelData *md, const double x[N_STATES], double dx[N_STATES]) {
    const double w1 = x[2], w2 = x[3];
    const double s1 = sin(x[0]), c1 = cos(x[0]), s2 = sin(x[1]), c2 = cos(x[1]);
    const double s12 = s1 * c2 + c1 * s2;
    double j11, j12, j22;
    mass_matrix(md, c2, &j11, &j12, &j22);
    const double hs = md->m2 * md->l1 * md->lc2 * s2;
    const double cor1 = -hs * (2.0 * w1 * w2 + w2 * w2);
    const double cor2 = hs * w1 * w1;
    const double g2 = md->m2 * md->lc2 * md->g * s12;
    const double g1 = (md->m1 * md->lc1 + md->m2 * md->l1) * md->g * s1 + g2;
    double f1 = md->b1 * w1, f2 = md->b2 * w2;
    if (md->fc1 != 0.0) f1 += md->fc1 * tanh(w1 / md->coulomb_width);
    if (md->fc2 != 0.0) f2 += md->fc2 * tanh(w2 / md->coulomb_width);
    const double r1 = md->tau1 + md->d_ext1 - (cor1 + g1 + f1);
    const double r2 = md->tau2 + md->d_ext2 - (cor2 + g2 + f2);
    const double det = j11 * j22 - j12 * j12;
    dx[0] = w1;
    dx[1] = w2;
    dx[2] = (j22 * r1 - j12 * r2) / det;
    dx[3] = (j11 * r2 - j12 * r1) / det;
}

static double model_energy(const ModelData *md, const double x[N_STATES]) {
    const double th1 = x[0], th2 = x[1], w1 = x[2], w2 = x[3];
    double j11, j12, j22;
    mass_matrix(md, cos(th2), &j11, &j12, &j22);
    const double kinetic = 0.5 * (w1 * (j11 * w1 + j12 * w2) + w2 * (j12 * w1 + j22 * w2));
    const double potential = (md->m1 * md->lc1 + md->m2 * md->l1) * md->g * (1.0 - cos(th1))
                           + md->m2 * md->lc2 * md->g * (1.0 - cos(th1 + th2));
    return kinetic + potential;
}

static int model_check_parameters(const ModelData *md, char *msg, size_t len) {
    if (md->lc1 > md->l1) {
        snprintf(msg, len, "lc1 = %.15g is not allowed: the centre of mass must lie on the link, "
                 "0 <= lc1 <= l1 = %.15g", md->lc1, md->l1);
        return 0;
    }
    if (md->lc2 > md->l2) {
        snprintf(msg, len, "lc2 = %.15g is not allowed: the centre of mass must lie on the link, "
                 "0 <= lc2 <= l2 = %.15g", md->lc2, md->l2);
        return 0;
    }
    /* J is positive definite for every theta2 iff J22 > 0 and det J > 0 at cos(theta2) = -1 and +1. */
    double j11, j12, j22;
    mass_matrix(md, 1.0, &j11, &j12, &j22);
    if (!(j22 > 0.0)) {
        snprintf(msg, len, "J22 = Jm2 + I2 + m2 lc2^2 = %.15g is not allowed: it must be > 0 "
                 "(lc2 = %g, I2 = %g, Jm2 = %g)", j22, md->lc2, md->I2, md->Jm2);
        return 0;
    }
    for (int k = 0; k < 2; k++) {
        mass_matrix(md, k == 0 ? 1.0 : -1.0, &j11, &j12, &j22);
        const double det = j11 * j22 - j12 * j12;
        if (!(det > 1e-12 * j11 * j22)) {
            snprintf(msg, len, "the mass matrix is singular at theta2 = %s (det = %.3g): J11 - J12^2/J22 must "
                     "be > 0; give link 1 an offset lc1 = %g or an inertia I1 + Jm1 = %g",
                     k == 0 ? "0" : "pi", det, md->lc1, md->I1 + md->Jm1);
            return 0;
        }
    }
    const double w0[2] = {md->omega1_0, md->omega2_0};
    for (int i = 0; i < 2; i++) {
        if (fabs(w0[i]) > md->omega_max) {
            snprintf(msg, len, "omega%d_0 = %.15g is not allowed: |omega%d_0| must be <= omega_max = %.15g rad/s",
                     i + 1, w0[i], i + 1, md->omega_max);
            return 0;
        }
    }
    return 1;
}

static int model_check_state(const ModelData *md, const double x[N_STATES], char *msg, size_t len) {
    static const char *names[N_STATES] = {"theta1", "theta2", "omega1", "omega2"};
    for (int i = 0; i < N_STATES; i++) {
        if (!isfinite(x[i])) {
            snprintf(msg, len, "state %s = %g is not finite", names[i], x[i]);
            return 0;
        }
    }
    for (int i = 2; i < N_STATES; i++) {
        if (fabs(x[i]) > md->omega_max) {
            snprintf(msg, len, "the state blew up: |%s| = %.15g rad/s exceeds omega_max = %.15g rad/s",
                     names[i], fabs(x[i]), md->omega_max);
            return 0;
        }
    }
    return 1;
}

/* Whether x is an allowed value of variable v (finite, and above its lower bound); else a message. */
static int model_check_value(const VariableInfo *v, double x, char *msg, size_t len) {
    if (!isfinite(x)) {
        snprintf(msg, len, "%s = %g is not allowed: it must be finite [%s]", v->name, x, v->unit);
        return 0;
    }
    if (v->has_lower && (v->strict ? !(x > v->lower) : !(x >= v->lower))) {
        snprintf(msg, len, "%s = %.15g is not allowed: it must be %s %g [%s]", v->name, x, v->strict ? ">" : ">=",
                 v->lower, v->unit);
        return 0;
    }
    return 1;
}

/* Every parameter and input of md allowed as fmi2SetReal allows it, and the state finite. */
static int model_check_values(const ModelData *md, char *msg, size_t len) {
    for (int vr = 0; vr < N_VARIABLES; vr++) {
        const VariableInfo *v = &VARIABLE_INFO[vr];
        double x = 0.0;
        if (v->kind != KIND_PARAMETER && v->kind != KIND_INPUT && v->kind != KIND_STATE) continue;
        model_get_real(md, (ValueReference)vr, &x);
        if (!model_check_value(v, x, msg, len)) return 0;
    }
    return 1;
}

/* model_check_state, and the outputs derived from the state finite: with extreme parameters (m1 = 1e308, ...)
 * alpha and the energy overflow although the state is finite. Once per doStep (not per RK4 substep). */
static int model_check_outputs(const ModelData *md, const double x[N_STATES], char *msg, size_t len) {
    if (!model_check_state(md, x, msg, len)) return 0;
    double dx[N_STATES];
    model_derivatives(md, x, dx);
    double energy = model_energy(md, x);
    if (!isfinite(dx[2]) || !isfinite(dx[3]) || !isfinite(energy)) {
        snprintf(msg, len, "the dynamics overflow: alpha1 = %g, alpha2 = %g, energy = %g are not all finite "
                 "(parameters too large for double precision)", dx[2], dx[3], energy);
        return 0;
    }
    return 1;
}

/* shape: a flat switch with one case per value reference (-Wswitch-enum checks it is complete) */
static int model_get_real(const ModelData *md, ValueReference vr, double *value) {
    double dx[N_STATES];
    switch (vr) {
    case vr_theta1: *value = md->x[0]; return 1;
    case vr_theta2: *value = md->x[1]; return 1;
    case vr_omega1: *value = md->x[2]; return 1;
    case vr_omega2: *value = md->x[3]; return 1;
    case vr_alpha1: model_derivatives(md, md->x, dx); *value = dx[2]; return 1;
    case vr_alpha2: model_derivatives(md, md->x, dx); *value = dx[3]; return 1;
    case vr_energy: *value = model_energy(md, md->x); return 1;
    case vr_tau1: *value = md->tau1; return 1;
    case vr_tau2: *value = md->tau2; return 1;
    case vr_m1: *value = md->m1; return 1;
    case vr_m2: *value = md->m2; return 1;
    case vr_l1: *value = md->l1; return 1;
    case vr_l2: *value = md->l2; return 1;
    case vr_lc1: *value = md->lc1; return 1;
    case vr_lc2: *value = md->lc2; return 1;
    case vr_I1: *value = md->I1; return 1;
    case vr_I2: *value = md->I2; return 1;
    case vr_Jm1: *value = md->Jm1; return 1;
    case vr_Jm2: *value = md->Jm2; return 1;
    case vr_b1: *value = md->b1; return 1;
    case vr_b2: *value = md->b2; return 1;
    case vr_fc1: *value = md->fc1; return 1;
    case vr_fc2: *value = md->fc2; return 1;
    case vr_g: *value = md->g; return 1;
    case vr_coulomb_width: *value = md->coulomb_width; return 1;
    case vr_theta1_0: *value = md->theta1_0; return 1;
    case vr_theta2_0: *value = md->theta2_0; return 1;
    case vr_omega1_0: *value = md->omega1_0; return 1;
    case vr_omega2_0: *value = md->omega2_0; return 1;
    case vr_solver_step: *value = md->solver_step; return 1;
    case vr_omega_max: *value = md->omega_max; return 1;
    case vr_d_ext1: *value = md->d_ext1; return 1;
    case vr_d_ext2: *value = md->d_ext2; return 1;
    default: return 0;
    }
}

/* shape: a flat switch with one case per value reference (-Wswitch-enum checks it is complete) */
static int model_set_real(ModelData *md, ValueReference vr, double value) {
    switch (vr) {
    case vr_theta1: case vr_theta2: case vr_omega1: case vr_omega2:
    case vr_alpha1: case vr_alpha2: case vr_energy:
        return 0; /* outputs */
    case vr_tau1: md->tau1 = value; return 1;
    case vr_tau2: md->tau2 = value; return 1;
    case vr_m1: md->m1 = value; return 1;
    case vr_m2: md->m2 = value; return 1;
    case vr_l1: md->l1 = value; return 1;
    case vr_l2: md->l2 = value; return 1;
    case vr_lc1: md->lc1 = value; return 1;
    case vr_lc2: md->lc2 = value; return 1;
    case vr_I1: md->I1 = value; return 1;
    case vr_I2: md->I2 = value; return 1;
    case vr_Jm1: md->Jm1 = value; return 1;
    case vr_Jm2: md->Jm2 = value; return 1;
    case vr_b1: md->b1 = value; return 1;
    case vr_b2: md->b2 = value; return 1;
    case vr_fc1: md->fc1 = value; return 1;
    case vr_fc2: md->fc2 = value; return 1;
    case vr_g: md->g = value; return 1;
    case vr_coulomb_width: md->coulomb_width = value; return 1;
    /* the states are calculated from their start values (initial="calculated") */
    case vr_theta1_0: md->theta1_0 = md->x[0] = value; return 1;
    case vr_theta2_0: md->theta2_0 = md->x[1] = value; return 1;
    case vr_omega1_0: md->omega1_0 = md->x[2] = value; return 1;
    case vr_omega2_0: md->omega2_0 = md->x[3] = value; return 1;
    case vr_solver_step: md->solver_step = value; return 1;
    case vr_omega_max: md->omega_max = value; return 1;
    case vr_d_ext1: md->d_ext1 = value; return 1;
    case vr_d_ext2: md->d_ext2 = value; return 1;
    default: return 0;
    }
}

#endif /* DP_MODEL_IN_GLUE */
