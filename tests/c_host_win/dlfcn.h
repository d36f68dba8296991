/* dlopen/dlsym/dlerror over LoadLibrary/GetProcAddress: lets the C hosts (tests/c_host/host.c,
 * unchanged but for the library's path under _WIN32, binaries/win64/MODEL_ID.dll; host3.c beside
 * this file) be cross-compiled for Windows with mingw-w64 and run under Wine
 * (tests/test_windows_binaries.py):
 *
 *   x86_64-w64-mingw32-gcc -Itests/c_host_win -Ifmus/native/include -D__USE_MINGW_ANSI_STDIO=1 \
 *       -static-libgcc -o host.exe tests/c_host/host.c
 *
 * (-Itests/c_host_win puts this file before any <dlfcn.h>; mingw-w64 has none.) Paths are taken
 * as given, with '/' turned into '\' (LoadLibrary wants backslashes); the library is loaded with
 * LOAD_WITH_ALTERED_SEARCH_PATH, as FMI hosts on Windows do, so a DLL beside it would be found. */
#ifndef SR_DLFCN_WIN_H
#define SR_DLFCN_WIN_H

#include <stdio.h>
#include <string.h>
#include <windows.h>

#define RTLD_NOW 2
#define RTLD_LOCAL 0
#define RTLD_GLOBAL 0x100

static char sr_dl_error[600];

static void *dlopen(const char *path, int flags)
{
    char native[4096];
    (void)flags;
    snprintf(native, sizeof native, "%s", path);
    for (char *p = native; *p; p++)
        if (*p == '/') *p = '\\';
    HMODULE lib = LoadLibraryExA(native, NULL, LOAD_WITH_ALTERED_SEARCH_PATH);
    if (!lib)
        snprintf(sr_dl_error, sizeof sr_dl_error, "LoadLibraryEx(%s) failed, error %lu", native,
                 (unsigned long)GetLastError());
    return (void *)lib;
}

static void *dlsym(void *lib, const char *name)
{
    FARPROC f = GetProcAddress((HMODULE)lib, name);
    if (!f)
        snprintf(sr_dl_error, sizeof sr_dl_error, "GetProcAddress(%s) failed, error %lu", name,
                 (unsigned long)GetLastError());
    void *p;
    memcpy(&p, &f, sizeof p);       /* (a function pointer as void *, as dlsym returns it) */
    return p;
}

static char *dlerror(void)
{
    return sr_dl_error;
}

#endif
