"""The native controller FMU's glue under AddressSanitizer and UBSan: a C driver compiled into one program with the
FMU's own sources (sources/adob_fmu.c of the built FMU, -fsanitize=address,undefined) runs the life cycle, every
predictor, the error paths of the setters and the clock, FMU states, and feeds fmi2DeSerializeFMUstate thousands
of mutated blobs of a real state, re-sealed with the FMU's own SHA-256 so that they reach the payload checks and
the kernel's image reader (bytes overwritten, truncated, extended), and hands the gate a freed and a foreign
state handle and a logger that frees the instance it is told about. A buffer overrun, a use after free, a leak or
undefined behaviour fails the program."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from fmpy import extract

DRIVER = r'''
#include "adob_fmu.c"

static void quiet(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e, (void)n, (void)s, (void)c, (void)m;
}

static fmi2Component g_self = NULL;
static void freeing(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e, (void)n, (void)s, (void)c, (void)m;
    fmi2Component x = g_self;
    g_self = NULL;
    if (x != NULL) fmi2FreeInstance(x);
}

static unsigned long long rng = 88172645463325252ULL;
static unsigned next(void) { rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17; return (unsigned)(rng >> 11); }

static fmi2Component init(const char *predictor, fmi2CallbackFunctions *cb) {
    fmi2Component c = fmi2Instantiate("asan", fmi2CoSimulation, ADOB_GUID, NULL, cb, fmi2False, fmi2True);
    fmi2ValueReference vp = VR_predictor, vq = VR_library_size;
    fmi2Integer lib = 600;
    fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    fmi2EnterInitializationMode(c);
    fmi2SetString(c, &vp, 1, &predictor);
    fmi2SetInteger(c, &vq, 1, &lib);
    if (fmi2ExitInitializationMode(c) != fmi2OK) { printf("init %s failed\n", predictor); exit(2); }
    return c;
}

static void drive(fmi2Component c, int k0, int k1) {
    fmi2ValueReference in[4] = {VR_theta1, VR_theta2, VR_omega1, VR_omega2};
    for (int k = k0; k < k1; ++k) {
        double t = k * 0.01, x[4] = {0.3 * sin(4.4 * t), 0.2 * cos(3.1 * t), 1.32 * cos(4.4 * t), -0.6 * sin(3.1 * t)};
        fmi2SetReal(c, in, 4, x);
        if (fmi2DoStep(c, t, 0.01, fmi2True) != fmi2OK) { printf("doStep failed at %d\n", k); exit(2); }
    }
}

int main(void) {
    fmi2CallbackFunctions cb = {quiet, calloc, free, NULL, NULL};
    const char *kinds[] = {"none", "estimate", "linear", "attractor", "attractor_literal"};
    for (int i = 0; i < 5; ++i) { fmi2Component c = init(kinds[i], &cb); drive(c, 0, 900); fmi2FreeInstance(c); }
    /* error paths */
    fmi2Component c = init("attractor", &cb);
    fmi2ValueReference bad = 9999, vts = VR_Ts, vs = VR_predictor;
    double big = 1e308;
    const char *longs = "xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx";
    fmi2SetReal(c, &bad, 1, &big);
    fmi2SetReal(c, &vts, 1, &big);
    fmi2SetString(c, &vs, 1, &longs);
    fmi2DoStep(c, 5.0, 0.01, fmi2True);
    fmi2DoStep(c, 0.0, -1.0, fmi2True);
    fmi2DoStep(c, 0.0, 1e9, fmi2True);
    drive(c, 0, 700);
    fmi2FMUstate s = NULL;
    size_t n = 0;
    fmi2GetFMUstate(c, &s);
    fmi2SerializedFMUstateSize(c, s, &n);
    unsigned char *blob = malloc(n), *m = malloc(n + 64);
    fmi2SerializeFMUstate(c, s, (fmi2Byte *)blob, n);
    int accepted = 0;
    for (int it = 0; it < 6000; ++it) {
        size_t len = n;
        memcpy(m, blob, n);
        int kind = it % 4;
        if (kind == 0) { size_t o = ADOB_STATE_HEADER + next() % (n - ADOB_STATE_HEADER); m[o] = (unsigned char)next(); }
        else if (kind == 1) { size_t o = ADOB_STATE_HEADER + 8 * (next() % ((n - ADOB_STATE_HEADER) / 8));
                              unsigned long long w = next() % 3 == 0 ? ~0ULL : (unsigned long long)next() << 32 | next();
                              memcpy(m + o, &w, len - o < 8 ? len - o : 8); }
        else if (kind == 2) len = ADOB_STATE_HEADER + next() % (n - ADOB_STATE_HEADER);
        else { len = n + 1 + next() % 32; memset(m + n, 0xAB, len - n); }
        /* re-seal: the length and checksum right, so that the contents are what is checked */
        for (int i = 0; i < 8; ++i) m[16 + i] = (unsigned char)((unsigned long long)(len - ADOB_STATE_HEADER) >> (8 * i));
        adob_sha256(m + ADOB_STATE_HEADER, len - ADOB_STATE_HEADER, m + 40);
        fmi2FMUstate d = NULL;
        if (fmi2DeSerializeFMUstate(c, (fmi2Byte *)m, len, &d) == fmi2OK) {
            ++accepted;
            if (fmi2SetFMUstate(c, d) == fmi2OK) drive(c, 700, 705);
            fmi2FreeFMUstate(c, &d);
            fmi2SetFMUstate(c, s);
        }
    }
    /* a freed handle and another instance's handle: refused, nothing read from them */
    fmi2FMUstate tmp = NULL, stale, theirs = NULL;
    fmi2GetFMUstate(c, &tmp);
    stale = tmp;
    fmi2FreeFMUstate(c, &tmp);
    if (fmi2SetFMUstate(c, stale) != fmi2Error || fmi2FreeFMUstate(c, &stale) != fmi2Error) {
        printf("a freed state handle was accepted\n");
        return 2;
    }
    fmi2Component other = init("estimate", &cb);
    fmi2GetFMUstate(other, &theirs);
    if (fmi2SetFMUstate(c, theirs) != fmi2Error) { printf("another instance's state handle was accepted\n"); return 2; }
    fmi2FreeFMUstate(other, &theirs);
    fmi2FreeInstance(other);
    /* the logger frees the instance whose refused call it is told about: freed when that call returns */
    fmi2CallbackFunctions fcb = {freeing, calloc, free, NULL, NULL};
    g_self = fmi2Instantiate("self-free", fmi2CoSimulation, ADOB_GUID, NULL, &fcb, fmi2False, fmi2True);
    fmi2ValueReference unknown = 9999;
    double one = 1.0;
    if (fmi2SetReal(g_self, &unknown, 1, &one) != fmi2Error || g_self != NULL) {
        printf("the self-freeing logger was not called\n");
        return 2;
    }
    fmi2FreeFMUstate(c, &s);
    fmi2Terminate(c);
    fmi2Reset(c);
    fmi2FreeInstance(c);
    free(blob), free(m);
    printf("ok accepted %d\n", accepted);
    return 0;
}
'''


@pytest.mark.slow
def test_native_fmu_is_clean_under_asan_and_ubsan(dist, tmp_path):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    src = Path(extract(str(dist / "AttractorDOB-native.fmu"), str(tmp_path / "fmu"))) / "sources"
    (tmp_path / "driver.c").write_text(DRIVER)
    exe = tmp_path / "driver"
    r = subprocess.run(["gcc", "-std=c99", "-O1", "-g", "-D_DEFAULT_SOURCE", "-fsanitize=address,undefined",
                        "-fno-sanitize-recover=all", f"-I{src}", str(tmp_path / "driver.c"), "-o", str(exe), "-lm"],
                       capture_output=True, text=True)
    if r.returncode != 0 and "asan" in r.stderr.lower():
        pytest.skip(f"gcc cannot build with the sanitizers here: {r.stderr[-300:]}")
    assert r.returncode == 0, r.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=600,
                         env={"ASAN_OPTIONS": "detect_leaks=1", "UBSAN_OPTIONS": "print_stacktrace=1"})
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-4000:]
    assert run.stdout.startswith("ok accepted ")
