/* frictwin's stepping kernel: the master's per-step loop (cosim.execution) in C.
 *
 * Python (cosim.kernel) hands it a run: the FMUs' Float64 get/set and doStep functions with
 * the very arguments the Python loop passes them (instances, value-reference arrays, pointers
 * into the bus), the exchange plan as arrays of actions (ordered: every action before the
 * sample; Jacobi: sets before, gets after the step), the connection transforms (factor,
 * offset, the run's noise draws, quantum), the call-marker cells (cosim.guard) and the batch
 * buffer. ``frictwin_kernel_run`` steps until the batch is full or the last point is
 * recorded, and returns earlier on a failing status (which action or step, and the status),
 * on an FMI 3.0 terminateSimulation flag, on a non-finite recorded value, or after about
 * ``budget_ns`` of wall time (so Python checks its signals between calls). Python does the
 * rest: failures, termination, flushing, observers.
 *
 * The arithmetic of a transfer is the Python path's, operation by operation (no contraction
 * into fused multiply-adds: built with -ffp-contract=off), so both paths give the same bits.
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <time.h>

typedef int (*fmi2_values)(void *, const unsigned *, size_t, double *);
typedef int (*fmi3_values)(void *, const unsigned *, size_t, double *, size_t);
typedef int (*fmi2_step)(void *, double, double, int);
typedef int (*fmi3_step)(void *, double, double, bool, bool *, bool *, bool *, double *);

enum { LAST_SUCCESS = 1 };  /* fmi2Warning / fmi3Warning: a status above it failed */

/* what frictwin_kernel_run returned for */
enum {
    K_PAUSE = 0,       /* the batch is full, the last point is recorded, or the time budget is spent */
    K_BEFORE = 1,      /* an action of the exchange before the sample failed: index, status */
    K_AFTER = 2,       /* an action of the Jacobi exchange after the step failed: index, status */
    K_STEP = 3,        /* a doStep failed: index (the step), status */
    K_FLAG = 4,        /* every doStep succeeded but an FMI 3.0 slave set terminateSimulation */
    K_NONFINITE = 5,   /* the row just recorded holds a non-finite value */
};

typedef struct {
    void *fn;              /* fmi2GetReal / fmi2SetReal / fmi3GetFloat64 / fmi3SetFloat64 */
    void *instance;
    const unsigned *vrs;
    size_t nvr;
    double *values;        /* in the bus */
    size_t nvalues;        /* FMI 3.0: elements */
    int32_t fmi3, is_set;
    int64_t label;
    int64_t plain0, plain_n;      /* this set's plain copies: pairs plain[2 i], plain[2 i + 1] */
    int64_t special0, special_n;  /* and its transforms */
} action;

typedef struct {
    int64_t source, target;
    double factor, offset, quantum;
    const double *noise;   /* noise[k], or NULL */
} transfer;

typedef struct {
    void *fn;              /* fmi2DoStep / fmi3DoStep */
    void *instance;
    int32_t fmi3, no_set_prior;
    int64_t label;
    bool *event, *terminate, *early;  /* FMI 3.0 out-arguments (the slave's own cells) */
    double *last;
} step;

typedef struct {
    double *bus;
    int64_t bus_len;
    const action *before, *after;
    int64_t n_before, n_after;
    const int64_t *plain;
    const transfer *special;
    const step *steps;
    int64_t n_steps;
    void *marker;          /* the call-marker cells: uint8 or int64 */
    int64_t marker_width;
    double *t_cell;        /* the time of the step under way (the watchdog and guard read it) */
    double h;
    int64_t start_ns, step_ns, last_k;
    double *buf;           /* rows x bus_len */
    int64_t *times;
    int64_t rows;
    int64_t budget_ns;
    /* state, in and out */
    int64_t k, row;        /* the point being worked on; rows of the batch filled */
    int64_t index, status; /* what failed */
} run;

static inline void mark(const run *r, int64_t label) {
    if (r->marker_width == 1)
        ((volatile uint8_t *)r->marker)[0] = (uint8_t)label;
    else
        ((volatile int64_t *)r->marker)[0] = label;
}

static inline double transform(const double *bus, const transfer *tr, int64_t k) {
    double value = bus[tr->source] * tr->factor;
    value = value + tr->offset;
    if (tr->noise) value = value + tr->noise[k];
    if (tr->quantum > 0.0) {
        double steps = value / tr->quantum + 0.5;
        if (isfinite(steps)) value = tr->quantum * floor(steps);
    }
    return value;
}

/* the actions of one exchange at point k; -1 or the index of the one that failed */
static int64_t exchange(run *r, const action *actions, int64_t n, int64_t k) {
    double *bus = r->bus;
    for (int64_t i = 0; i < n; i++) {
        const action *a = &actions[i];
        mark(r, a->label);
        if (a->is_set) {
            const int64_t *p = r->plain + 2 * a->plain0;
            for (int64_t j = 0; j < a->plain_n; j++) bus[p[2 * j + 1]] = bus[p[2 * j]];
            const transfer *s = r->special + a->special0;
            for (int64_t j = 0; j < a->special_n; j++) bus[s[j].target] = transform(bus, &s[j], k);
        }
        int status = a->fmi3 ? ((fmi3_values)a->fn)(a->instance, a->vrs, a->nvr, a->values, a->nvalues)
                             : ((fmi2_values)a->fn)(a->instance, a->vrs, a->nvr, a->values);
        if (status > LAST_SUCCESS) {
            r->status = status;
            return i;
        }
    }
    return -1;
}

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

/* Run from r->k: its exchange and sample first (``from_step`` 0), or the step from it (point
 * r->k recorded already). Returns one of K_*; r->k, r->row, r->index, r->status say where. */
int frictwin_kernel_run(run *r, int from_step) {
    const int64_t deadline = now_ns() + r->budget_ns;
    int64_t k = r->k, row = r->row, failed, count = 0;
    for (;;) {
        if (from_step) {
            const double t = (double)(r->start_ns + k * r->step_ns) / 1e9;
            *(volatile double *)r->t_cell = t;
            bool flagged = false;
            for (int64_t i = 0; i < r->n_steps; i++) {
                const step *s = &r->steps[i];
                mark(r, s->label);
                int status = s->fmi3 ? ((fmi3_step)s->fn)(s->instance, t, r->h, s->no_set_prior != 0, s->event,
                                                          s->terminate, s->early, s->last)
                                     : ((fmi2_step)s->fn)(s->instance, t, r->h, s->no_set_prior);
                if (status > LAST_SUCCESS) {
                    r->k = k, r->row = row, r->index = i, r->status = status;
                    return K_STEP;
                }
                if (s->fmi3 && *s->terminate) flagged = true;
            }
            if (flagged) {
                r->k = k, r->row = row;
                return K_FLAG;
            }
            if (r->n_after && (failed = exchange(r, r->after, r->n_after, k + 1)) >= 0) {
                r->k = k, r->row = row, r->index = failed;
                return K_AFTER;
            }
            k++;
        }
        from_step = 1;
        if ((failed = exchange(r, r->before, r->n_before, k)) >= 0) {
            r->k = k, r->row = row, r->index = failed;
            return K_BEFORE;
        }
        double *out = r->buf + row * r->bus_len;
        const double *bus = r->bus;
        bool finite = true;
        for (int64_t j = 0; j < r->bus_len; j++) {
            out[j] = bus[j];
            finite &= isfinite(bus[j]) != 0;
        }
        r->times[row] = r->start_ns + k * r->step_ns;
        row++;
        if (!finite || row == r->rows || k == r->last_k || ((++count & 7) == 0 && now_ns() >= deadline)) {
            r->k = k, r->row = row;
            return finite ? K_PAUSE : K_NONFINITE;
        }
    }
}

/* The version of this interface, checked by the loader. */
int frictwin_kernel_version(void) { return 1; }
