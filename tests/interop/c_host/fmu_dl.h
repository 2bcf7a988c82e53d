/*
 * Loading an FMU's shared library on Linux (dlopen) and on Windows (LoadLibrary), so that the same host
 * source compiles with gcc for linux64 and with MinGW-w64 for win64 (run under Wine in the tests).
 *
 *   FMU_PLATFORM / FMU_LIB_SUFFIX   the FMU's binaries/ folder and library suffix for this build
 *   fmu_lib_open(path)              NULL on failure; fmu_lib_error() then says why
 *   fmu_lib_sym(lib, name)          the exported function, or NULL
 */
#ifndef FMU_DL_H
#define FMU_DL_H

#include <stdio.h>

#ifdef _WIN32
#include <windows.h>
#define FMU_PLATFORM "win64"
#define FMU_LIB_SUFFIX ".dll"
typedef HMODULE fmu_lib;
static fmu_lib fmu_lib_open(const char *path) { return LoadLibraryA(path); }
static void *fmu_lib_sym(fmu_lib lib, const char *name) { return (void *)(INT_PTR)GetProcAddress(lib, name); }
static const char *fmu_lib_error(void) {
    static char buf[64];
    snprintf(buf, sizeof buf, "Windows error %lu", (unsigned long)GetLastError());
    return buf;
}
#else
#include <dlfcn.h>
#define FMU_PLATFORM "linux64"
#define FMU_LIB_SUFFIX ".so"
typedef void *fmu_lib;
static fmu_lib fmu_lib_open(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *fmu_lib_sym(fmu_lib lib, const char *name) { return dlsym(lib, name); }
static const char *fmu_lib_error(void) { return dlerror(); }
#endif

#endif
