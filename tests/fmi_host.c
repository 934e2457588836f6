/* A minimal FMI 2.0 co-simulation host in C, as FMI tools load FMUs: dlopen() of
 * binaries/linux64/<id>.so with RTLD_LAZY | RTLD_LOCAL, nothing else in the environment.
 *
 *   fmi_host STEPS H FREE_ORDER UNLOAD SPEC [SPEC ...]
 *   SPEC = DIR,ID,GUID,NOUT,VR..,NIN,VR=VALUE..   (one FMU; fields separated by commas)
 *
 * Each FMU, extracted in DIR: instantiate -> setupExperiment(0) -> set the inputs
 * (VR=VALUE, a Real) -> enter/exit initialization -> STEPS x (set inputs, doStep(t, H)),
 * then its NOUT Real outputs are printed as "ID vr value" (%.17g), then every FMU is
 * terminated and freed in FREE_ORDER ("forward" or "reverse") and, if UNLOAD is 1, its
 * library dlclose()d.  Messages of the FMUs' logger go to stderr.  Exit status 0 only if
 * every call returned fmi2OK or fmi2Warning; 3 when an fmi2Instantiate returned NULL.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAXV 512

typedef struct {
    const char *dir, *id, *guid;
    void *lib;
    fmi2Component c;
    size_t nout, nin;
    fmi2ValueReference out[MAXV], in[MAXV];
    fmi2Real inval[MAXV];
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
} Fmu;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s] %s (status %d): ", name, category, status);
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

static void *sym(Fmu *f, const char *name) {
    void *p = dlsym(f->lib, name);
    if (!p) {
        fprintf(stderr, "%s: no symbol %s\n", f->id, name);
        exit(2);
    }
    return p;
}

static int check(Fmu *f, const char *what, fmi2Status st) {
    if (st > fmi2Warning) {
        fprintf(stderr, "%s: %s returned %d\n", f->id, what, st);
        return 1;
    }
    return 0;
}

static void parse(Fmu *f, char *spec) {
    char *save = NULL;
    f->dir = strtok_r(spec, ",", &save);
    f->id = strtok_r(NULL, ",", &save);
    f->guid = strtok_r(NULL, ",", &save);
    f->nout = strtoul(strtok_r(NULL, ",", &save), NULL, 10);
    for (size_t i = 0; i < f->nout; i++) f->out[i] = strtoul(strtok_r(NULL, ",", &save), NULL, 10);
    f->nin = strtoul(strtok_r(NULL, ",", &save), NULL, 10);
    for (size_t i = 0; i < f->nin; i++) {
        char *kv = strtok_r(NULL, ",", &save), *eq = strchr(kv, '=');
        *eq = '\0';
        f->in[i] = strtoul(kv, NULL, 10);
        f->inval[i] = strtod(eq + 1, NULL);
    }
}

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: fmi_host STEPS H forward|reverse UNLOAD SPEC...\n");
        return 2;
    }
    int steps = atoi(argv[1]), unload = atoi(argv[4]), n = argc - 5, bad = 0;
    double h = strtod(argv[2], NULL);
    int reverse = strcmp(argv[3], "reverse") == 0;
    Fmu *fmus = calloc(n, sizeof(Fmu));
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    for (int i = 0; i < n; i++) {
        Fmu *f = &fmus[i];
        parse(f, argv[5 + i]);
        char path[4096], uri[4200];
        snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", f->dir, f->id);
        snprintf(uri, sizeof uri, "file://%s/resources", f->dir);
        f->lib = dlopen(path, RTLD_LAZY | RTLD_LOCAL);
        if (!f->lib) {
            fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
            return 2;
        }
        f->instantiate = sym(f, "fmi2Instantiate");
        f->free_instance = sym(f, "fmi2FreeInstance");
        f->setup = sym(f, "fmi2SetupExperiment");
        f->enter = sym(f, "fmi2EnterInitializationMode");
        f->exit_init = sym(f, "fmi2ExitInitializationMode");
        f->terminate = sym(f, "fmi2Terminate");
        f->set_real = sym(f, "fmi2SetReal");
        f->get_real = sym(f, "fmi2GetReal");
        f->do_step = sym(f, "fmi2DoStep");
        f->c = f->instantiate(f->id, fmi2CoSimulation, f->guid, uri, &cb, fmi2False, fmi2True);
        if (!f->c) {
            fprintf(stderr, "%s: fmi2Instantiate returned NULL\n", f->id);
            return 3;
        }
        bad |= check(f, "fmi2SetupExperiment", f->setup(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        if (f->nin) bad |= check(f, "fmi2SetReal", f->set_real(f->c, f->in, f->nin, f->inval));
        bad |= check(f, "fmi2EnterInitializationMode", f->enter(f->c));
        bad |= check(f, "fmi2ExitInitializationMode", f->exit_init(f->c));
    }
    for (int k = 0; k < steps && !bad; k++)
        for (int i = 0; i < n && !bad; i++) {
            Fmu *f = &fmus[i];
            if (f->nin) bad |= check(f, "fmi2SetReal", f->set_real(f->c, f->in, f->nin, f->inval));
            bad |= check(f, "fmi2DoStep", f->do_step(f->c, k * h, h, fmi2True));
        }
    for (int i = 0; i < n && !bad; i++) {
        Fmu *f = &fmus[i];
        fmi2Real v[MAXV];
        bad |= check(f, "fmi2GetReal", f->get_real(f->c, f->out, f->nout, v));
        for (size_t j = 0; j < f->nout && !bad; j++) printf("%s %u %.17g\n", f->id, f->out[j], v[j]);
    }
    for (int j = 0; j < n; j++) {
        Fmu *f = &fmus[reverse ? n - 1 - j : j];
        if (!bad) bad |= check(f, "fmi2Terminate", f->terminate(f->c));
        f->free_instance(f->c);
        if (unload && dlclose(f->lib) != 0) {
            fprintf(stderr, "dlclose %s: %s\n", f->id, dlerror());
            bad = 1;
        }
    }
    fflush(stdout);
    free(fmus);
    return bad;
}
