/*
 * Closed-loop FMI 2.0 Co-Simulation host in C: a plant and a controller, Gauss-Seidel at one communication step h
 * (the harness's default ordering): at each t_k the controller reads the plant's outputs, steps, and the plant
 * reads the controller's outputs and steps. No Python anywhere; compiles for linux64 and win64 (fmu_dl.h).
 *
 * usage: loop_host <plant_dir> <plant_id> <plant_guid> <ctrl_dir> <ctrl_id> <ctrl_guid> <n_steps> <h>
 *                  --p2c VR,...=VR,...  (plant outputs -> controller inputs)
 *                  --c2p VR,...=VR,...  (controller outputs -> plant inputs)
 *                  [--get-p VR,...] [--get-c VR,...]   (recorded after each step, plant's then controller's)
 *                  [--set-p VR=REAL] [--set-c VR=REAL] [--int-c VR=INT] [--str-c VR=TEXT]   (at initialisation)
 * Output: "step <k> <t> <values...>" (%.17g) per step, then "done". Exit: 0 ok, 2 instantiate, 3 a call, 4 usage.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_dl.h"

#define MAXV 32

typedef struct {
    fmi2Component c;
    fmi2SetRealTYPE *SetReal;
    fmi2GetRealTYPE *GetReal;
    fmi2DoStepTYPE *DoStep;
} Fmu;

typedef struct {
    fmi2ValueReference vr[MAXV];
    size_t n;
} Vrs;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env, (void)category;
    char buf[4096];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    printf("LOG %s status=%d: %s\n", name ? name : "?", (int)status, buf);
}

static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};

static void parse_vrs(char *s, Vrs *out) {
    out->n = 0;
    for (char *t = strtok(s, ","); t && out->n < MAXV; t = strtok(NULL, ",")) out->vr[out->n++] = (unsigned)atoi(t);
}

#define CHECK(call)                                                                                             \
    do {                                                                                                        \
        if ((call) > fmi2Warning) { printf("error %s\n", #call); fflush(stdout); exit(3); }                     \
    } while (0)

/* load and instantiate; the start values are applied by the caller in initialization mode */
static fmu_lib load(const char *dir, const char *ident, const char *guid, const char *name, Fmu *f) {
    char lib[4096], res[4200];
    snprintf(lib, sizeof lib, "%s/binaries/" FMU_PLATFORM "/%s" FMU_LIB_SUFFIX, dir, ident);
    snprintf(res, sizeof res, "file://%s/resources", dir);
    fmu_lib h = fmu_lib_open(lib);
    if (!h) { printf("cannot load %s: %s\n", lib, fmu_lib_error()); exit(4); }
    fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)fmu_lib_sym(h, "fmi2Instantiate");
    f->SetReal = (fmi2SetRealTYPE *)fmu_lib_sym(h, "fmi2SetReal");
    f->GetReal = (fmi2GetRealTYPE *)fmu_lib_sym(h, "fmi2GetReal");
    f->DoStep = (fmi2DoStepTYPE *)fmu_lib_sym(h, "fmi2DoStep");
    if (!inst || !f->SetReal || !f->GetReal || !f->DoStep) { printf("missing fmi2 functions in %s\n", lib); exit(4); }
    f->c = inst(name, fmi2CoSimulation, guid, res, &cb, fmi2False, fmi2False);
    if (!f->c) { printf("instantiate %s returned NULL\n", name); exit(2); }
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)fmu_lib_sym(h, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)fmu_lib_sym(h, "fmi2EnterInitializationMode");
    CHECK(setup(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(enter(f->c));
    return h;
}

static void exit_init(fmu_lib h, Fmu *f) {
    fmi2ExitInitializationModeTYPE *leave = (fmi2ExitInitializationModeTYPE *)fmu_lib_sym(h, "fmi2ExitInitializationMode");
    CHECK(leave(f->c));
}

int main(int argc, char **argv) {
    if (argc < 9) { fprintf(stderr, "usage: see source\n"); return 4; }
    Fmu p, c;
    fmu_lib hp = load(argv[1], argv[2], argv[3], "plant", &p);
    fmu_lib hc = load(argv[4], argv[5], argv[6], "controller", &c);
    int n = atoi(argv[7]);
    double h = atof(argv[8]);
    Vrs p_out = {{0}, 0}, c_in = {{0}, 0}, c_out = {{0}, 0}, p_in = {{0}, 0}, get_p = {{0}, 0}, get_c = {{0}, 0};
    fmi2SetIntegerTYPE *SetInteger = (fmi2SetIntegerTYPE *)fmu_lib_sym(hc, "fmi2SetInteger");
    fmi2SetStringTYPE *SetString = (fmi2SetStringTYPE *)fmu_lib_sym(hc, "fmi2SetString");
    for (int i = 9; i + 1 < argc; i += 2) {
        char *a = argv[i], *v = argv[i + 1], *eq = strchr(v, '=');
        if (strcmp(a, "--p2c") == 0 || strcmp(a, "--c2p") == 0) {
            if (!eq) return 4;
            *eq = '\0';
            parse_vrs(v, a[2] == 'p' ? &p_out : &c_out);
            parse_vrs(eq + 1, a[2] == 'p' ? &c_in : &p_in);
        } else if (strcmp(a, "--get-p") == 0) parse_vrs(v, &get_p);
        else if (strcmp(a, "--get-c") == 0) parse_vrs(v, &get_c);
        else if (eq && (strcmp(a, "--set-p") == 0 || strcmp(a, "--set-c") == 0)) {
            fmi2ValueReference vr = (unsigned)atoi(v);
            double x = atof(eq + 1);
            CHECK((a[6] == 'p' ? &p : &c)->SetReal((a[6] == 'p' ? &p : &c)->c, &vr, 1, &x));
        } else if (eq && strcmp(a, "--int-c") == 0) {
            fmi2ValueReference vr = (unsigned)atoi(v);
            fmi2Integer x = atoi(eq + 1);
            CHECK(SetInteger(c.c, &vr, 1, &x));
        } else if (eq && strcmp(a, "--str-c") == 0) {
            fmi2ValueReference vr = (unsigned)atoi(v);
            fmi2String x = eq + 1;
            CHECK(SetString(c.c, &vr, 1, &x));
        } else { fprintf(stderr, "bad argument %s\n", a); return 4; }
    }
    if (p_out.n != c_in.n || c_out.n != p_in.n) return 4;
    exit_init(hp, &p);
    exit_init(hc, &c);
    double x[MAXV];
    for (int k = 0; k < n; ++k) {
        double t = k * h;
        CHECK(p.GetReal(p.c, p_out.vr, p_out.n, x));
        CHECK(c.SetReal(c.c, c_in.vr, c_in.n, x));
        CHECK(c.DoStep(c.c, t, h, fmi2True));
        CHECK(c.GetReal(c.c, c_out.vr, c_out.n, x));
        CHECK(p.SetReal(p.c, p_in.vr, p_in.n, x));
        CHECK(p.DoStep(p.c, t, h, fmi2True));
        printf("step %d %.17g", k + 1, (k + 1) * h);
        CHECK(p.GetReal(p.c, get_p.vr, get_p.n, x));
        for (size_t j = 0; j < get_p.n; ++j) printf(" %.17g", x[j]);
        CHECK(c.GetReal(c.c, get_c.vr, get_c.n, x));
        for (size_t j = 0; j < get_c.n; ++j) printf(" %.17g", x[j]);
        printf("\n");
    }
    printf("done\n");
    fflush(stdout);
    return 0;
}
