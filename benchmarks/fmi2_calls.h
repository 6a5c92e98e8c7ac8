/* The FMI 2.0 co-simulation calls the benchmarks' C harnesses (c_loop.c, model_cost.c) take from
 * an FMU binary with dlsym, as plain function-pointer types. */
#ifndef FRICTWIN_BENCHMARKS_FMI2_CALLS_H
#define FRICTWIN_BENCHMARKS_FMI2_CALLS_H
#include <stddef.h>

typedef void *fmi2Component;
typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, int);
    void *componentEnvironment;
} fmi2CallbackFunctions;
typedef fmi2Component (*instantiate_f)(const char *, int, const char *, const char *, const fmi2CallbackFunctions *,
                                       int, int);
typedef int (*setup_f)(fmi2Component, int, double, double, int, double);
typedef int (*mode_f)(fmi2Component);
typedef int (*get_reals_f)(fmi2Component, const unsigned *, size_t, double *);
typedef int (*set_reals_f)(fmi2Component, const unsigned *, size_t, const double *);
typedef int (*ints_f)(fmi2Component, const unsigned *, size_t, const int *);
typedef int (*step_f)(fmi2Component, double, double, int);
typedef void (*free_f)(fmi2Component);

#endif
