/* The plain C loop master_speed.py compares our master with: FMI 2.0 co-simulation FMUs
 * dlopen-ed, instantiated, initialised, and stepped with an ordered exchange at every
 * communication point, every exchanged value copied into a row buffer (no file).
 *
 * The plan comes on stdin (written by benchmarks/master_speed.py from the scenario: the same
 * calls, value references and copies as the master's ordered plan, so both compute the same
 * bits):
 *
 *   instances N      then N lines: binary modelIdentifier guid resourceURI instanceName
 *   params M         then M lines: instance R|I|B vr value
 *   bus B            slots of the value bus (a row)
 *   steps n step_ns  n steps of step_ns nanoseconds from t = 0
 *   actions A        then A lines: get|set instance nvr vr... slot0 npairs src dst ...
 *
 * It prints the seconds from setupExperiment to the last step, and the XOR over the row buffer
 * of each value's bits times (2 slot + 1) modulo 2^64, so that equal values in other slots (the
 * copies of a generated system) do not cancel (master_speed.py checks it against our master's rows).
 *
 *   cc -O2 -o c_loop c_loop.c -ldl && ./c_loop < plan.txt
 */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <inttypes.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2_calls.h"

typedef struct {
    fmi2Component c;
    setup_f setup;
    mode_f enter, exit_init, terminate;
    get_reals_f get;
    set_reals_f set;
    ints_f set_int, set_bool;
    step_f step;
    free_f free_instance;
} fmu;

typedef struct {
    int is_set, inst;
    size_t nvr;
    unsigned *vrs;
    long slot0, npairs;
    long *pairs;
} action;

static void logger(void *env, const char *name, int status, const char *category, const char *message, ...) {
    (void)env, (void)name, (void)status, (void)category, (void)message;
}

static void *symbol(void *lib, const char *id, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "c_loop: %s has no %s\n", id, name);
        exit(1);
    }
    return f;
}

static void check(int status, const char *what) {
    if (status > 1) {
        fprintf(stderr, "c_loop: %s returned %d\n", what, status);
        exit(1);
    }
}

int main(void) {
    int n_inst, n_params, n_actions;
    long bus_len, n_steps, step_ns;
    char binary[4096], id[256], guid[256], resources[4096], name[256], kind[8];
    static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    if (scanf(" instances %d", &n_inst) != 1) return 2;
    fmu *fmus = calloc((size_t)n_inst, sizeof *fmus);
    for (int i = 0; i < n_inst; i++) {
        if (scanf(" %4095s %255s %255s %4095s %255s", binary, id, guid, resources, name) != 5) return 2;
        void *lib = dlopen(binary, RTLD_NOW | RTLD_LOCAL);
        if (!lib) {
            fprintf(stderr, "c_loop: %s\n", dlerror());
            return 1;
        }
        fmu *f = &fmus[i];
        f->setup = (setup_f)symbol(lib, id, "fmi2SetupExperiment");
        f->enter = (mode_f)symbol(lib, id, "fmi2EnterInitializationMode");
        f->exit_init = (mode_f)symbol(lib, id, "fmi2ExitInitializationMode");
        f->terminate = (mode_f)symbol(lib, id, "fmi2Terminate");
        f->get = (get_reals_f)symbol(lib, id, "fmi2GetReal");
        f->set = (set_reals_f)symbol(lib, id, "fmi2SetReal");
        f->set_int = (ints_f)symbol(lib, id, "fmi2SetInteger");
        f->set_bool = (ints_f)symbol(lib, id, "fmi2SetBoolean");
        f->step = (step_f)symbol(lib, id, "fmi2DoStep");
        f->free_instance = (free_f)symbol(lib, id, "fmi2FreeInstance");
        f->c = ((instantiate_f)symbol(lib, id, "fmi2Instantiate"))(name, 1, guid, resources, &callbacks, 0, 0);
        if (!f->c) {
            fprintf(stderr, "c_loop: %s could not be instantiated\n", name);
            return 1;
        }
    }
    if (scanf(" params %d", &n_params) != 1) return 2;
    int *p_inst = calloc((size_t)n_params + 1, sizeof *p_inst);
    char *p_kind = calloc((size_t)n_params + 1, 1);
    unsigned *p_vr = calloc((size_t)n_params + 1, sizeof *p_vr);
    double *p_value = calloc((size_t)n_params + 1, sizeof *p_value);
    for (int i = 0; i < n_params; i++) {
        if (scanf(" %d %7s %u %lf", &p_inst[i], kind, &p_vr[i], &p_value[i]) != 4) return 2;
        p_kind[i] = kind[0];
    }
    if (scanf(" bus %ld steps %ld %ld actions %d", &bus_len, &n_steps, &step_ns, &n_actions) != 4) return 2;
    action *actions = calloc((size_t)n_actions, sizeof *actions);
    for (int i = 0; i < n_actions; i++) {
        action *a = &actions[i];
        if (scanf(" %7s %d %zu", kind, &a->inst, &a->nvr) != 3) return 2;
        a->is_set = strcmp(kind, "set") == 0;
        a->vrs = calloc(a->nvr, sizeof *a->vrs);
        for (size_t j = 0; j < a->nvr; j++)
            if (scanf(" %u", &a->vrs[j]) != 1) return 2;
        if (scanf(" %ld %ld", &a->slot0, &a->npairs) != 2) return 2;
        a->pairs = calloc(2 * (size_t)a->npairs + 1, sizeof *a->pairs);
        for (long j = 0; j < 2 * a->npairs; j++)
            if (scanf(" %ld", &a->pairs[j]) != 1) return 2;
    }
    double *bus = calloc((size_t)bus_len, sizeof *bus);
    double *rows = malloc((size_t)(n_steps + 1) * (size_t)bus_len * sizeof *rows);
    memset(rows, 0, (size_t)(n_steps + 1) * (size_t)bus_len * sizeof *rows); /* its pages, before the clock */
    const double h = (double)step_ns / 1e9;

    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int i = 0; i < n_inst; i++) {
        check(fmus[i].setup(fmus[i].c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment");
        for (int p = 0; p < n_params; p++) {
            if (p_inst[p] != i) continue;
            int as_int = (int)p_value[p];
            if (p_kind[p] == 'R') check(fmus[i].set(fmus[i].c, &p_vr[p], 1, &p_value[p]), "fmi2SetReal");
            else if (p_kind[p] == 'I') check(fmus[i].set_int(fmus[i].c, &p_vr[p], 1, &as_int), "fmi2SetInteger");
            else check(fmus[i].set_bool(fmus[i].c, &p_vr[p], 1, &as_int), "fmi2SetBoolean");
        }
        check(fmus[i].enter(fmus[i].c), "fmi2EnterInitializationMode");
    }
    for (long k = -1; k <= n_steps; k++) { /* k = -1: the exchange in initialisation mode */
        for (int i = 0; i < n_actions; i++) {
            const action *a = &actions[i];
            const fmu *f = &fmus[a->inst];
            if (a->is_set) {
                for (long j = 0; j < a->npairs; j++) bus[a->pairs[2 * j + 1]] = bus[a->pairs[2 * j]];
                check(f->set(f->c, a->vrs, a->nvr, bus + a->slot0), "fmi2SetReal");
            } else {
                check(f->get(f->c, a->vrs, a->nvr, bus + a->slot0), "fmi2GetReal");
            }
        }
        if (k < 0) {
            for (int i = 0; i < n_inst; i++) check(fmus[i].exit_init(fmus[i].c), "fmi2ExitInitializationMode");
            continue;
        }
        memcpy(rows + k * bus_len, bus, (size_t)bus_len * sizeof *bus);
        if (k == n_steps) break;
        const double t = (double)(k * step_ns) / 1e9;
        for (int i = 0; i < n_inst; i++) check(fmus[i].step(fmus[i].c, t, h, 1), "fmi2DoStep");
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);

    uint64_t bits = 0;
    for (long i = 0; i < (n_steps + 1) * bus_len; i++) {
        uint64_t u;
        memcpy(&u, &rows[i], sizeof u);
        bits ^= u * (2 * (uint64_t)(i % bus_len) + 1);
    }
    printf("%.9f %016" PRIx64 "\n", (double)(t1.tv_sec - t0.tv_sec) + (double)(t1.tv_nsec - t0.tv_nsec) / 1e9, bits);
    for (int i = 0; i < n_inst; i++) {
        fmus[i].terminate(fmus[i].c);
        fmus[i].free_instance(fmus[i].c);
    }
    return 0;
}
