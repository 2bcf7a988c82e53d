/*
 * FMI host through OSP libcosim's C library (libcosimc.so from the libcosimpy wheel, which ships no header):
 * the few functions used are declared here from libcosim's public C API (cosim.h).
 *
 * usage: cosim_host <fmu_path> <n_steps> <step_size_seconds> [--set VR=VALUE]... [--get VR[,VR...]] [--trace]
 *                   [--instances K]
 * Output: "step <k> inst<i> <t> <v1> ..." with --trace, "final inst<i> <v1> ..." (%.17g), "done".
 * Exit code: 0 ok, 2 slave creation failed, 3 a libcosim call failed, 4 usage.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct cosim_execution_s cosim_execution;
typedef struct cosim_slave_s cosim_slave;
typedef struct cosim_observer_s cosim_observer;
typedef int64_t cosim_time_point;
typedef int64_t cosim_duration;
typedef uint32_t cosim_value_reference;
typedef int cosim_slave_index;

cosim_execution *cosim_execution_create(cosim_time_point start_time, cosim_duration step_size);
int cosim_execution_destroy(cosim_execution *execution);
cosim_slave *cosim_local_slave_create(const char *fmu_path, const char *instance_name);
int cosim_local_slave_destroy(cosim_slave *slave);
cosim_slave_index cosim_execution_add_slave(cosim_execution *execution, cosim_slave *slave);
cosim_observer *cosim_last_value_observer_create(void);
int cosim_observer_destroy(cosim_observer *observer);
int cosim_execution_add_observer(cosim_execution *execution, cosim_observer *observer);
int cosim_execution_set_real_initial_value(cosim_execution *execution, cosim_slave_index slave_index,
                                           cosim_value_reference vr, double value);
int cosim_execution_step(cosim_execution *execution, size_t num_steps);
int cosim_observer_slave_get_real(cosim_observer *observer, cosim_slave_index slave,
                                  const cosim_value_reference variables[], size_t nv, double values[]);
const char *cosim_last_error_message(void);
int cosim_log_setup_simple_console_logging(void);
void cosim_log_set_output_level(int level);

#define MAXV 64
#define MAXI 8

static int fail(const char *what) {
    printf("error %s: %s\n", what, cosim_last_error_message());
    fflush(stdout);
    return 3;
}

int main(int argc, char **argv) {
    if (argc < 4) { fprintf(stderr, "usage: see source\n"); return 4; }
    const char *fmu = argv[1];
    int n_steps = atoi(argv[2]);
    double h = atof(argv[3]);
    cosim_value_reference set_vr[MAXV], get_vr[MAXV];
    double set_val[MAXV], v[MAXV];
    size_t n_set = 0, n_get = 0;
    int trace = 0, n_inst = 1;
    for (int i = 4; i < argc; ++i) {
        if (strcmp(argv[i], "--set") == 0 && i + 1 < argc) {
            unsigned vr; double x;
            if (sscanf(argv[++i], "%u=%lf", &vr, &x) != 2) return 4;
            set_vr[n_set] = vr; set_val[n_set++] = x;
        } else if (strcmp(argv[i], "--get") == 0 && i + 1 < argc) {
            for (char *t = strtok(argv[++i], ","); t && n_get < MAXV; t = strtok(NULL, ",")) get_vr[n_get++] = (unsigned)atoi(t);
        } else if (strcmp(argv[i], "--trace") == 0) trace = 1;
        else if (strcmp(argv[i], "--instances") == 0 && i + 1 < argc) {
            n_inst = atoi(argv[++i]);
            if (n_inst < 1 || n_inst > MAXI) return 4;
        } else { fprintf(stderr, "bad argument %s\n", argv[i]); return 4; }
    }
    cosim_log_setup_simple_console_logging();
    cosim_log_set_output_level(3); /* warning */
    const int64_t h_ns = (int64_t)(h * 1e9 + 0.5);
    cosim_execution *ex = cosim_execution_create(0, h_ns);
    if (!ex) return fail("cosim_execution_create");
    cosim_slave *slaves[MAXI];
    cosim_slave_index idx[MAXI];
    for (int k = 0; k < n_inst; ++k) {
        char name[32];
        snprintf(name, sizeof name, "inst%d", k);
        slaves[k] = cosim_local_slave_create(fmu, name);
        if (!slaves[k]) { printf("error cosim_local_slave_create: %s\n", cosim_last_error_message()); return 2; }
        idx[k] = cosim_execution_add_slave(ex, slaves[k]);
        if (idx[k] < 0) return fail("cosim_execution_add_slave");
        for (size_t j = 0; j < n_set; ++j)
            if (cosim_execution_set_real_initial_value(ex, idx[k], set_vr[j], set_val[j]) != 0)
                return fail("cosim_execution_set_real_initial_value");
    }
    cosim_observer *obs = cosim_last_value_observer_create();
    if (!obs || cosim_execution_add_observer(ex, obs) != 0) return fail("observer");
    for (int i = 0; i < n_steps; ++i) {
        if (cosim_execution_step(ex, 1) != 0) return fail("cosim_execution_step");
        if (trace) {
            for (int k = 0; k < n_inst; ++k) {
                if (cosim_observer_slave_get_real(obs, idx[k], get_vr, n_get, v) != 0) return fail("get_real");
                printf("step %d inst%d %.17g", i + 1, k, (i + 1) * h);
                for (size_t j = 0; j < n_get; ++j) printf(" %.17g", v[j]);
                printf("\n");
            }
        }
    }
    for (int k = 0; k < n_inst; ++k) {
        if (cosim_observer_slave_get_real(obs, idx[k], get_vr, n_get, v) != 0) return fail("get_real");
        printf("final inst%d", k);
        for (size_t j = 0; j < n_get; ++j) printf(" %.17g", v[j]);
        printf("\n");
    }
    cosim_execution_destroy(ex);
    cosim_observer_destroy(obs);
    for (int k = 0; k < n_inst; ++k) cosim_local_slave_destroy(slaves[k]);
    printf("done\n");
    fflush(stdout);
    return 0;
}
