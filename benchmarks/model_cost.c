/* The doStep of one FMI 2.0 co-simulation FMU timed in C (benchmarks/model_cost.py): dlopen-ed,
 * instantiated, then REPEAT times reset, set up, parameters set, initialised, and stepped with
 * the inputs given for every step (fmi2SetReal, fmi2DoStep); it prints the fastest repeat's
 * seconds for the stepping loop. On stdin:
 *
 *   binary modelIdentifier guid resourceURI
 *   params M      then M lines: R|I|B vr value
 *   inputs K vr...
 *   steps n step_ns repeat
 *   n lines of K values
 *
 *   cc -O2 -o model_cost model_cost.c -ldl && ./model_cost < plan.txt
 */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2_calls.h"

static void logger(void *env, const char *name, int status, const char *category, const char *message, ...) {
    (void)env, (void)name, (void)status, (void)category, (void)message;
}

static void *symbol(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "model_cost: no %s\n", name);
        exit(1);
    }
    return f;
}

static void check(int status, const char *what) {
    if (status > 1) {
        fprintf(stderr, "model_cost: %s returned %d\n", what, status);
        exit(1);
    }
}

static void need(int ok) {
    if (!ok) {
        fprintf(stderr, "model_cost: bad plan on stdin\n");
        exit(1);
    }
}

int main(void) {
    char binary[4096], id[256], guid[256], uri[4096], kind[8];
    long m, k, n, step_ns, repeat, i, j, r;
    double best = -1.0;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    need(scanf("%4095s %255s %255s %4095s", binary, id, guid, uri) == 4);
    void *lib = dlopen(binary, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "model_cost: %s\n", dlerror());
        return 1;
    }
    fmi2Component c = ((instantiate_f)symbol(lib, "fmi2Instantiate"))(id, 1, guid, uri, &cb, 0, 0);
    setup_f setup = (setup_f)symbol(lib, "fmi2SetupExperiment");
    mode_f reset = (mode_f)symbol(lib, "fmi2Reset"), enter = (mode_f)symbol(lib, "fmi2EnterInitializationMode");
    mode_f exit_init = (mode_f)symbol(lib, "fmi2ExitInitializationMode");
    set_reals_f set = (set_reals_f)symbol(lib, "fmi2SetReal");
    ints_f set_int = (ints_f)symbol(lib, "fmi2SetInteger"), set_bool = (ints_f)symbol(lib, "fmi2SetBoolean");
    step_f step = (step_f)symbol(lib, "fmi2DoStep");
    need(c != NULL && scanf(" params %ld", &m) == 1 && m >= 0);
    char *kinds = malloc((size_t)m + 1);
    unsigned *pvr = malloc(((size_t)m + 1) * sizeof(unsigned));
    double *pval = malloc(((size_t)m + 1) * sizeof(double));
    for (i = 0; i < m; i++) {
        need(scanf("%7s %u %lf", kind, &pvr[i], &pval[i]) == 3);
        kinds[i] = kind[0];
    }
    need(scanf(" inputs %ld", &k) == 1 && k >= 0);
    unsigned *vrs = malloc(((size_t)k + 1) * sizeof(unsigned));
    for (i = 0; i < k; i++) need(scanf("%u", &vrs[i]) == 1);
    need(scanf(" steps %ld %ld %ld", &n, &step_ns, &repeat) == 3 && n > 0 && step_ns > 0 && repeat > 0);
    double *rows = malloc(((size_t)(n * k) + 1) * sizeof(double));
    for (i = 0; i < n * k; i++) need(scanf("%lf", &rows[i]) == 1);
    for (r = 0; r < repeat; r++) {
        struct timespec a, b;
        check(reset(c), "fmi2Reset");
        check(setup(c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment");
        for (i = 0; i < m; i++) {
            int v = (int)pval[i];
            check(kinds[i] == 'R' ? set(c, &pvr[i], 1, &pval[i])
                  : kinds[i] == 'I' ? set_int(c, &pvr[i], 1, &v) : set_bool(c, &pvr[i], 1, &v), "a parameter");
        }
        check(enter(c), "fmi2EnterInitializationMode");
        check(exit_init(c), "fmi2ExitInitializationMode");
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (j = 0; j < n; j++) {
            if (k) set(c, vrs, (size_t)k, rows + j * k);
            check(step(c, (double)(j * step_ns) / 1e9, (double)step_ns / 1e9, 1), "fmi2DoStep");
        }
        clock_gettime(CLOCK_MONOTONIC, &b);
        double s = (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec);
        if (best < 0 || s < best) best = s;
    }
    printf("%.9f\n", best);
    return 0;
}
