/* rifi's FMU binary for linux64: it finds a Python environment, then hands every FMI call
 * to pythonfmu's own binary (binaries/linux64/<model>_pythonfmu.so).
 *
 * Why a loader in front of pythonfmu 0.7.0's binary, and not that binary alone:
 * - that binary does not link libpython: it needs a host that already has Python's symbols
 *   in its global scope (a Python process). A C host that dlopen()s the FMU with
 *   RTLD_LOCAL gets "undefined symbol: _Py_NoneStruct". Linking libpython would not be
 *   enough either: numpy's and Python's own extension modules look Python's symbols up in
 *   the global scope, so libpython must be loaded RTLD_GLOBAL, which only dlopen() can do.
 * - its embedded interpreter starts with plain Py_Initialize(): it takes the first python3
 *   on PATH and its home, not the environment the FMU was built for.
 * - it calls Py_Finalize() when its library is unloaded; numpy and boost.python (pin) do
 *   not survive a finalisation (SIGSEGV after fmi2FreeInstance).
 *
 * So this loader, on the first fmi2Instantiate of the process:
 * 1. uses the interpreter already running in the process if there is one (a Python host,
 *    or a second rifi FMU), after checking its version;
 * 2. otherwise dlopen()s libpython3.X RTLD_GLOBAL and starts it with an isolated PyConfig
 *    whose executable is the environment's python (RIFI_PYTHON, else the one recorded at
 *    build time in resources/rifi_python.txt): Python's own start-up then finds the venv
 *    (pyvenv.cfg), its site-packages and their .pth files, and ignores PYTHONHOME,
 *    PYTHONPATH and the host's signal handlers;
 * 3. imports the packages the bundled code needs and reports a missing one through the
 *    FMI logger (fmi2Instantiate returns NULL), never by crashing;
 * 4. dlopen()s pythonfmu's binary (local scope) and forwards every call to it unchanged:
 *    one copy per process.  A copy already loaded with the same GNU build ID (an earlier
 *    extraction's, or another rifi FMU's: every rifi FMU carries the same file) is used
 *    again.  glibc never unloads that binary (its STB_GNU_UNIQUE symbols make it NODELETE),
 *    so a host that extracts the FMU afresh for each run (fmpy's simulate_fmu, OSP libcosim)
 *    kept one more ~0.3 MB copy mapped at every run, whether it unloaded this loader or not.
 * Python is never finalised: it lives until the process exits, as in a Python host.
 * After each instance is made the loader empties pythonfmu's static PyState (its exported
 * finalizePythonInterpreter()): at process exit pythonfmu's C++ static destructor and its
 * ELF destructor would otherwise both release it, the second in freed memory.
 *
 * Only the Python C API's types come from Python.h: every function is looked up with
 * dlsym, so this library has no undefined Python symbol (it is linked with -z defs).
 */
#define _GNU_SOURCE
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <dlfcn.h>
#include <elf.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <link.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define STR_(x) #x
#define STR(x) STR_(x)
#define PY_MM STR(PY_MAJOR_VERSION) "." STR(PY_MINOR_VERSION)
#define LIBPYTHON "libpython" PY_MM ".so.1.0"
#define MSG 2048

/* ---- the Python C API, looked up at run time ------------------------------------------ */
#define PY_API(X)                                                                          \
    X(Py_IsInitialized) X(Py_GetVersion) X(PyConfig_InitIsolatedConfig)                    \
    X(PyConfig_SetBytesString) X(Py_InitializeFromConfig) X(PyConfig_Clear)                \
    X(PyStatus_Exception) X(PyEval_SaveThread) X(PyGILState_Ensure) X(PyGILState_Release)  \
    X(PyImport_ImportModule) X(PyErr_Fetch) X(PyObject_Str) X(PyUnicode_AsUTF8)            \
    X(Py_DecRef) X(PySys_GetObject)
#define PY_DECL(n) static __typeof__(&n) p_##n;
PY_API(PY_DECL)

/* ---- pythonfmu's binary ----------------------------------------------------------------- */
#define FMI_API(X)                                                                         \
    X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment)   \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate)          \
    X(fmi2Reset) X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString)       \
    X(fmi2SetReal) X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString)                    \
    X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate)                              \
    X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate)      \
    X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives)                         \
    X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus)       \
    X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) X(fmi2GetBooleanStatus)                   \
    X(fmi2GetStringStatus)
#define FMI_DECL(n) static __typeof__(&n) r_##n;
FMI_API(FMI_DECL)
static void (*r_finalizePythonInterpreter)(void);

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static int ready = 0;              /* this copy of the loader has found Python and pythonfmu */
static char failure[MSG];          /* why not, once it failed for good */

static int fail(char *err, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, MSG, fmt, ap);
    va_end(ap);
    return -1;
}

/* The folder of this library, e.g. <fmu>/binaries/linux64. */
static int own_dir(char *out, size_t n) {
    Dl_info info;
    if (!dladdr((void *)&own_dir, &info) || !info.dli_fname) return -1;
    char *real = realpath(info.dli_fname, NULL);
    if (!real) return -1;
    char *slash = strrchr(real, '/');
    if (slash) *slash = '\0';
    snprintf(out, n, "%s", real);
    free(real);
    return 0;
}

/* key=value lines of resources/rifi_python.txt (written by build_fmus.py). */
static int recorded(const char *dir, const char *key, char *out, size_t n) {
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s/../../resources/rifi_python.txt", dir);
    FILE *f = fopen(path, "r");
    if (!f) return -1;
    char line[PATH_MAX + 64];
    size_t klen = strlen(key);
    int found = -1;
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = '\0';
        if (strncmp(line, key, klen) == 0 && line[klen] == '=') {
            snprintf(out, n, "%s", line + klen + 1);
            found = 0;
            break;
        }
    }
    fclose(f);
    return found;
}

static int exists(const char *path) { return access(path, F_OK) == 0; }

/* The prefix whose lib/ holds libpython and the standard library of the python at exe:
 * the base installation of a venv (pyvenv.cfg: home = <prefix>/bin), else <exe>/../.. */
static void base_prefix(const char *exe, char *out, size_t n) {
    char dir[PATH_MAX], cfg[PATH_MAX], line[PATH_MAX + 16];
    snprintf(dir, sizeof dir, "%s", exe);
    char *slash = strrchr(dir, '/');
    if (slash) *slash = '\0';
    for (int up = 0; up < 2; up++) {
        snprintf(cfg, sizeof cfg, up ? "%s/../pyvenv.cfg" : "%s/pyvenv.cfg", dir);
        FILE *f = fopen(cfg, "r");
        if (!f) continue;
        while (fgets(line, sizeof line, f)) {
            char *v = line;
            if (strncmp(v, "home", 4) != 0) continue;
            v += 4;
            while (*v == ' ' || *v == '\t') v++;
            if (*v++ != '=') continue;
            while (*v == ' ' || *v == '\t') v++;
            v[strcspn(v, "\r\n")] = '\0';
            snprintf(out, n, "%s/..", v);    /* home is the base python's bin folder */
            fclose(f);
            return;
        }
        fclose(f);
    }
    char *real = realpath(exe, NULL);
    snprintf(dir, sizeof dir, "%s", real ? real : exe);
    free(real);
    slash = strrchr(dir, '/');
    if (slash) *slash = '\0';
    snprintf(out, n, "%s/..", dir);
}

#define PY_LOAD(n) if (!(p_##n = (__typeof__(&n))dlsym(lib, #n))) return fail(err, \
    "rifi: %s has no %s: not a CPython " PY_MM " library", where, #n);
static int load_api(void *lib, const char *where, char *err) {
    PY_API(PY_LOAD)
    return 0;
}

/* "ExcType: message" of the pending Python exception (GIL held). */
static void pending_error(char *out, size_t n) {
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    p_PyErr_Fetch(&type, &value, &tb);
    const char *name = type ? ((PyTypeObject *)type)->tp_name : "error";
    PyObject *s = value ? p_PyObject_Str(value) : NULL;
    const char *text = s ? p_PyUnicode_AsUTF8(s) : NULL;
    snprintf(out, n, "%s: %s", name, text ? text : "(no message)");
    if (s) p_Py_DecRef(s);
    if (type) p_Py_DecRef(type);
    if (value) p_Py_DecRef(value);
    if (tb) p_Py_DecRef(tb);
}

static int start_python(const char *dir, char *err) {
    /* 1. an interpreter already in the process (Python host, or an earlier rifi FMU) */
    void *lib = RTLD_DEFAULT;
    const char *where = "the process";
    char exe[PATH_MAX] = "", libpath[PATH_MAX] = "";
    const char *chosen = getenv("RIFI_PYTHON");
    int running = 0;
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        if (load_api(RTLD_DEFAULT, where, err)) return -1;
        running = p_Py_IsInitialized();
    }
    if (running) {
        const char *v = p_Py_GetVersion();
        if (strncmp(v, PY_MM ".", strlen(PY_MM) + 1) != 0)
            return fail(err, "rifi: this FMU was built for Python " PY_MM " but the process "
                        "already runs Python %.20s; rebuild it with `rifi build --python` for "
                        "that interpreter", v);
    } else {
        /* 2. start the environment's interpreter */
        if (chosen && *chosen) snprintf(exe, sizeof exe, "%s", chosen);
        else if (recorded(dir, "executable", exe, sizeof exe))
            return fail(err, "rifi: no RIFI_PYTHON and no resources/rifi_python.txt in the FMU; "
                        "set RIFI_PYTHON to the python of an environment with the packages of "
                        "resources/requirements.txt");
        if (access(exe, X_OK) != 0)
            return fail(err, "rifi: the Python %s%s does not exist or is not executable; set "
                        "RIFI_PYTHON to the python (Python " PY_MM ") of an environment with "
                        "the packages of resources/requirements.txt",
                        exe, chosen && *chosen ? " (RIFI_PYTHON)" : " recorded at build time");
        char prefix[PATH_MAX], landmark[PATH_MAX + 32];
        base_prefix(exe, prefix, sizeof prefix);
        snprintf(landmark, sizeof landmark, "%s/lib/python" PY_MM "/os.py", prefix);
        if (!exists(landmark))
            return fail(err, "rifi: %s is not a Python " PY_MM " (no %s); this FMU was built for "
                        "Python " PY_MM ": point RIFI_PYTHON at one, or rebuild the FMU with "
                        "`rifi build --python %s`", exe, landmark, exe);
        if (!(chosen && *chosen) && recorded(dir, "libpython", libpath, sizeof libpath) == 0
            && exists(libpath)) {
            /* the library recorded at build time */
        } else {
            const char *tries[] = {"%s/lib/" LIBPYTHON, "%s/lib/x86_64-linux-gnu/" LIBPYTHON};
            libpath[0] = '\0';
            for (size_t i = 0; i < sizeof tries / sizeof *tries && !libpath[0]; i++) {
                char p[PATH_MAX + 64];
                snprintf(p, sizeof p, tries[i], prefix);
                if (exists(p)) snprintf(libpath, sizeof libpath, "%s", p);
            }
            if (!libpath[0]) snprintf(libpath, sizeof libpath, "%s", LIBPYTHON);  /* ld.so's search */
        }
        lib = dlopen(libpath, RTLD_NOW | RTLD_GLOBAL);
        if (!lib)
            return fail(err, "rifi: cannot load %s for %s: %s (a Python built without "
                        "--enable-shared cannot host FMUs outside a Python process)",
                        libpath, exe, dlerror());
        where = libpath;
        if (load_api(lib, where, err)) return -1;
        if (!p_Py_IsInitialized()) {
            PyConfig config;
            p_PyConfig_InitIsolatedConfig(&config);
            PyStatus st = p_PyConfig_SetBytesString(&config, &config.executable, exe);
            if (!p_PyStatus_Exception(st)) st = p_Py_InitializeFromConfig(&config);
            p_PyConfig_Clear(&config);
            if (p_PyStatus_Exception(st))
                return fail(err, "rifi: Python at %s failed to start: %s%s%s", exe,
                            st.func ? st.func : "", st.func ? ": " : "",
                            st.err_msg ? st.err_msg : "unknown error");
            p_PyEval_SaveThread();     /* release the GIL: pythonfmu takes it per call */
        }
    }
    /* 3. the packages the bundled code imports */
    char need[1024] = "", dists[1024] = "", *save = NULL;
    recorded(dir, "imports", need, sizeof need);
    recorded(dir, "packages", dists, sizeof dists);
    PyGILState_STATE g = p_PyGILState_Ensure();
    int rc = 0;
    for (char *name = strtok_r(need, " ", &save); name && !rc; name = strtok_r(NULL, " ", &save)) {
        PyObject *m = p_PyImport_ImportModule(name);
        if (m) { p_Py_DecRef(m); continue; }
        char why[MSG / 2];
        pending_error(why, sizeof why);
        PyObject *e = p_PySys_GetObject("executable");       /* borrowed */
        PyObject *es = e ? p_PyObject_Str(e) : NULL;
        const char *es_s = es ? p_PyUnicode_AsUTF8(es) : NULL;
        rc = fail(err, "rifi: the Python environment %s cannot import %s (%s); this FMU needs "
                  "%s (Python " PY_MM "). Install them there (resources/requirements.txt) or set "
                  "RIFI_PYTHON to the python of an environment that has them",
                  es_s && *es_s ? es_s : (exe[0] ? exe : "of this process"), name, why, dists);
        if (es) p_Py_DecRef(es);
    }
    p_PyGILState_Release(g);
    return rc;
}

/* ---- one pythonfmu binary per process ----------------------------------------------------- */
#define BUILD_ID_MAX 64

/* The GNU build ID among the ELF notes [p, p + n), aligned to `align`; its length, or 0. */
#define ALIGN_UP(x, a) (((x) + (a) - 1) & ~((size_t)(a) - 1))
static size_t note_build_id(const unsigned char *p, size_t n, size_t align, unsigned char *out) {
    size_t off = 0;
    if (align != 8) align = 4;               /* as glibc reads notes */
    while (off + sizeof(ElfW(Nhdr)) <= n) {
        const ElfW(Nhdr) *h = (const ElfW(Nhdr) *)(p + off);
        size_t name = off + sizeof *h, desc = ALIGN_UP(name + h->n_namesz, align);
        if (desc + h->n_descsz > n) break;
        if (h->n_type == NT_GNU_BUILD_ID && h->n_namesz == 4 && memcmp(p + name, "GNU", 4) == 0
            && h->n_descsz > 0 && h->n_descsz <= BUILD_ID_MAX) {
            memcpy(out, p + desc, h->n_descsz);
            return h->n_descsz;
        }
        off = ALIGN_UP(desc + h->n_descsz, align);
    }
    return 0;
}

/* The GNU build ID of the ELF file at path (read from its PT_NOTE segments), or 0. */
static size_t file_build_id(const char *path, unsigned char *out) {
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) return 0;
    size_t got = 0;
    ElfW(Ehdr) eh;
    ElfW(Phdr) ph[64];
    unsigned char notes[4096];
    if (pread(fd, &eh, sizeof eh, 0) == (ssize_t)sizeof eh && memcmp(eh.e_ident, ELFMAG, SELFMAG) == 0
        && eh.e_ident[EI_CLASS] == ELFCLASS64 && eh.e_phentsize == sizeof *ph
        && eh.e_phnum <= sizeof ph / sizeof *ph
        && pread(fd, ph, eh.e_phnum * sizeof *ph, eh.e_phoff) == (ssize_t)(eh.e_phnum * sizeof *ph))
        for (size_t i = 0; i < eh.e_phnum && !got; i++)
            if (ph[i].p_type == PT_NOTE && ph[i].p_filesz <= sizeof notes
                && pread(fd, notes, ph[i].p_filesz, ph[i].p_offset) == (ssize_t)ph[i].p_filesz)
                got = note_build_id(notes, ph[i].p_filesz, ph[i].p_align, out);
    close(fd);
    return got;
}

struct twin { const unsigned char *id; size_t n; char name[PATH_MAX]; };

/* dl_iterate_phdr callback: stop at the first loaded object whose build ID is t->id. */
static int find_twin(struct dl_phdr_info *info, size_t size, void *data) {
    struct twin *t = data;
    if (!info->dlpi_name || !info->dlpi_name[0]) return 0;
    for (int i = 0; i < info->dlpi_phnum; i++) {
        const ElfW(Phdr) *ph = &info->dlpi_phdr[i];
        unsigned char id[BUILD_ID_MAX];
        if (ph->p_type != PT_NOTE) continue;
        size_t n = note_build_id((const unsigned char *)(info->dlpi_addr + ph->p_vaddr),
                                 ph->p_memsz, ph->p_align, id);
        if (n == t->n && memcmp(id, t->id, n) == 0) {
            snprintf(t->name, sizeof t->name, "%s", info->dlpi_name);
            return 1;
        }
    }
    return 0;
}

/* A handle on a copy of the binary at path already loaded in the process, or NULL. */
static void *loaded_twin(const char *path) {
    unsigned char id[BUILD_ID_MAX];
    struct twin t = {id, file_build_id(path, id), ""};
    if (!t.n || !dl_iterate_phdr(find_twin, &t)) return NULL;
    /* by the name it was loaded under: no file is opened (it may be deleted by now) */
    return dlopen(t.name, RTLD_NOW | RTLD_NOLOAD);
}

#define FMI_LOAD(n) if (!(r_##n = (__typeof__(&n))dlsym(h, #n))) \
    return fail(err, "rifi: %s has no %s", path, #n);
static int load_pythonfmu(const char *dir, char *err) {
    char model[256], path[PATH_MAX + 300];
    if (recorded(dir, "model", model, sizeof model))
        return fail(err, "rifi: resources/rifi_python.txt names no model");
    snprintf(path, sizeof path, "%s/%s_pythonfmu.so", dir, model);
    /* never closed: Python objects made through it live as long as the interpreter */
    void *h = loaded_twin(path);
    if (!h) h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) return fail(err, "rifi: cannot load pythonfmu's binary: %s", dlerror());
    FMI_API(FMI_LOAD)
    r_finalizePythonInterpreter = (void (*)(void))dlsym(h, "finalizePythonInterpreter");
    return 0;
}

/* 0 when Python and pythonfmu are ready in this process; else the reason in err. */
static int ensure_ready(char *err) {
    pthread_mutex_lock(&lock);
    int rc = 0;
    if (!ready) {
        char dir[PATH_MAX];
        if (failure[0]) rc = fail(err, "%s", failure);
        else if (own_dir(dir, sizeof dir)) rc = fail(err, "rifi: cannot find the FMU's folder");
        else if ((rc = start_python(dir, err)) == 0 && (rc = load_pythonfmu(dir, err)) == 0)
            ready = 1;
        /* a Python that started badly cannot be restarted in this process: remember why */
        if (rc && p_Py_IsInitialized && p_Py_IsInitialized())
            snprintf(failure, sizeof failure, "%s", err);
    }
    pthread_mutex_unlock(&lock);
    return rc;
}

/* ---- the FMI 2.0 entry points ------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    char err[MSG];
    if (ensure_ready(err)) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "error", "%s", err);
        else
            fprintf(stderr, "%s\n", err);
        return NULL;
    }
    fmi2Component c = r_fmi2Instantiate(instanceName, fmuType, guid, resourceLocation,
                                        functions, visible, loggingOn);
    if (r_finalizePythonInterpreter) r_finalizePythonInterpreter();
    return c;
}

/* kept for hosts that called it on pythonfmu's binary; the loader has already done it */
void finalizePythonInterpreter(void) {
    if (r_finalizePythonInterpreter) r_finalizePythonInterpreter();
}

/* Every other call goes to pythonfmu unchanged; before a successful fmi2Instantiate there
 * is no component to call it on. */
#define FWD(ret, name, params, args, none)                                                 \
    ret name params {                                                                      \
        if (!r_##name) return none;                                                        \
        return r_##name args;                                                              \
    }
#define C fmi2Component c
FWD(fmi2Status, fmi2SetDebugLogging, (C, fmi2Boolean on, size_t n, const fmi2String cat[]),
    (c, on, n, cat), fmi2Error)
void fmi2FreeInstance(C) { if (r_fmi2FreeInstance && c) r_fmi2FreeInstance(c); }
FWD(fmi2Status, fmi2SetupExperiment, (C, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
    fmi2Boolean stopDef, fmi2Real stop), (c, tolDef, tol, t0, stopDef, stop), fmi2Error)
FWD(fmi2Status, fmi2EnterInitializationMode, (C), (c), fmi2Error)
FWD(fmi2Status, fmi2ExitInitializationMode, (C), (c), fmi2Error)
FWD(fmi2Status, fmi2Terminate, (C), (c), fmi2Error)
FWD(fmi2Status, fmi2Reset, (C), (c), fmi2Error)
FWD(fmi2Status, fmi2GetReal, (C, const fmi2ValueReference vr[], size_t n, fmi2Real v[]),
    (c, vr, n, v), fmi2Error)
FWD(fmi2Status, fmi2GetInteger, (C, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
    (c, vr, n, v), fmi2Error)
FWD(fmi2Status, fmi2GetBoolean, (C, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
    (c, vr, n, v), fmi2Error)
FWD(fmi2Status, fmi2GetString, (C, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
    (c, vr, n, v), fmi2Error)
FWD(fmi2Status, fmi2SetReal, (C, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]),
    (c, vr, n, v), fmi2Error)
FWD(fmi2Status, fmi2SetInteger, (C, const fmi2ValueReference vr[], size_t n,
    const fmi2Integer v[]), (c, vr, n, v), fmi2Error)
FWD(fmi2Status, fmi2SetBoolean, (C, const fmi2ValueReference vr[], size_t n,
    const fmi2Boolean v[]), (c, vr, n, v), fmi2Error)
FWD(fmi2Status, fmi2SetString, (C, const fmi2ValueReference vr[], size_t n,
    const fmi2String v[]), (c, vr, n, v), fmi2Error)
FWD(fmi2Status, fmi2GetFMUstate, (C, fmi2FMUstate *s), (c, s), fmi2Error)
FWD(fmi2Status, fmi2SetFMUstate, (C, fmi2FMUstate s), (c, s), fmi2Error)
FWD(fmi2Status, fmi2FreeFMUstate, (C, fmi2FMUstate *s), (c, s), fmi2Error)
FWD(fmi2Status, fmi2SerializedFMUstateSize, (C, fmi2FMUstate s, size_t *n), (c, s, n), fmi2Error)
FWD(fmi2Status, fmi2SerializeFMUstate, (C, fmi2FMUstate s, fmi2Byte b[], size_t n),
    (c, s, b, n), fmi2Error)
FWD(fmi2Status, fmi2DeSerializeFMUstate, (C, const fmi2Byte b[], size_t n, fmi2FMUstate *s),
    (c, b, n, s), fmi2Error)
FWD(fmi2Status, fmi2GetDirectionalDerivative, (C, const fmi2ValueReference u[], size_t nu,
    const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real dv[]),
    (c, u, nu, z, nz, dz, dv), fmi2Error)
FWD(fmi2Status, fmi2SetRealInputDerivatives, (C, const fmi2ValueReference vr[], size_t n,
    const fmi2Integer order[], const fmi2Real v[]), (c, vr, n, order, v), fmi2Error)
FWD(fmi2Status, fmi2GetRealOutputDerivatives, (C, const fmi2ValueReference vr[], size_t n,
    const fmi2Integer order[], fmi2Real v[]), (c, vr, n, order, v), fmi2Error)
FWD(fmi2Status, fmi2DoStep, (C, fmi2Real t, fmi2Real h, fmi2Boolean noPrior), (c, t, h, noPrior),
    fmi2Error)
FWD(fmi2Status, fmi2CancelStep, (C), (c), fmi2Error)
FWD(fmi2Status, fmi2GetStatus, (C, const fmi2StatusKind k, fmi2Status *v), (c, k, v), fmi2Error)
FWD(fmi2Status, fmi2GetRealStatus, (C, const fmi2StatusKind k, fmi2Real *v), (c, k, v), fmi2Error)
FWD(fmi2Status, fmi2GetIntegerStatus, (C, const fmi2StatusKind k, fmi2Integer *v), (c, k, v),
    fmi2Error)
FWD(fmi2Status, fmi2GetBooleanStatus, (C, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v),
    fmi2Error)
FWD(fmi2Status, fmi2GetStringStatus, (C, const fmi2StatusKind k, fmi2String *v), (c, k, v),
    fmi2Error)
