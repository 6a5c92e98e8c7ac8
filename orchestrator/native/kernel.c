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
 * With ``threads = N`` (``frictwin_kernel_pool``) the doSteps of a point, independent once its
 * exchange is done, run in N contiguous groups: the calling thread takes one, N - 1 pool threads
 * the others, a barrier per point; every step of the point is taken and the first failing one
 * in order is reported, the statuses of all of them in ``statuses``.
 *
 * A worker thread (``frictwin_kernel_worker``/``start``/``wait``/``free``) runs the batches
 * while the main thread hands the previous one to the observers; a crash on it waits for that
 * hand-over (``frictwin_kernel_chain``/``hold``) before the native guard names it.
 *
 * The arithmetic of a transfer is the Python path's, operation by operation (no contraction
 * into fused multiply-adds: built with -ffp-contract=off), so both paths give the same bits.
 */
#define _GNU_SOURCE
#include <limits.h>
#include <linux/futex.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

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
    int32_t fmi3, is_set;  /* fmi3: 0 FMI 2.0, 1 FMI 3.0, 2 an input table's get (no call) */
    int64_t label;
    int64_t plain0, plain_n;      /* this set's plain copies: pairs plain[2 i], plain[2 i + 1] */
    int64_t special0, special_n;  /* and its transforms */
    const char *table;     /* a table's get: row k of ``table`` (``width`` bytes) into values */
    int64_t width;
    int64_t every;         /* at points k with k % every == 0 only (a slave of a longer step) */
} action;

typedef struct {
    int64_t source, target;
    double factor, offset, quantum;
    const double *noise;   /* noise[k], or NULL */
} transfer;

typedef struct {
    void *fn;              /* fmi2DoStep / fmi3DoStep */
    void *instance;
    int32_t fmi3, no_set_prior;  /* fmi3: 0 FMI 2.0, 1 FMI 3.0, 2 an input table (no call) */
    int64_t label;
    bool *event, *terminate, *early;  /* FMI 3.0 out-arguments (the slave's own cells) */
    double *last;
    double h;              /* its communication step: every times the run's */
    int64_t every;         /* it steps from points k with k % every == 0 only */
} step;

typedef struct pool pool;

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
    int64_t rest_label;    /* written to the marker at every return (-1: left as it is) */
    /* state, in and out */
    int64_t k, row;        /* the point being worked on; rows of the batch filled */
    int64_t index, status; /* what failed */
    pool *pool;            /* the threads stepping a point's groups (frictwin_kernel_pool), or NULL */
    int64_t *statuses;     /* with a pool: each step's status at the point it returned at */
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
        if (a->every > 1 && k % a->every) continue;
        mark(r, a->label);
        if (a->is_set) {
            const int64_t *p = r->plain + 2 * a->plain0;
            for (int64_t j = 0; j < a->plain_n; j++) bus[p[2 * j + 1]] = bus[p[2 * j]];
            const transfer *s = r->special + a->special0;
            for (int64_t j = 0; j < a->special_n; j++) bus[s[j].target] = transform(bus, &s[j], k);
        }
        if (a->fmi3 == 2) {
            memcpy(a->values, a->table + k * a->width, (size_t)a->width);
            continue;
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

static int run_batch(run *r, int from_step);
static int step_parallel(run *r, int64_t k, double t);

/* The doSteps of point k from t: K_PAUSE when each succeeded, else K_STEP (r->index the step,
 * r->status its status) or K_FLAG (an FMI 3.0 slave set terminateSimulation). */
static inline int step_point(run *r, int64_t k, double t) {
    if (r->pool) return step_parallel(r, k, t);
    bool flagged = false;
    for (int64_t i = 0; i < r->n_steps; i++) {
        const step *s = &r->steps[i];
        if (s->fmi3 == 2) continue; /* a table counts its steps: Python sets its k */
        if (s->every > 1 && k % s->every) continue;
        mark(r, s->label);
        int status = s->fmi3 ? ((fmi3_step)s->fn)(s->instance, t, s->h, s->no_set_prior != 0, s->event, s->terminate,
                                                  s->early, s->last)
                             : ((fmi2_step)s->fn)(s->instance, t, s->h, s->no_set_prior);
        if (status > LAST_SUCCESS) {
            r->index = i, r->status = status;
            return K_STEP;
        }
        if (s->fmi3 == 1 && *s->terminate) flagged = true;
    }
    return flagged ? K_FLAG : K_PAUSE;
}

/* Run from r->k: its exchange and sample first (``from_step`` 0), or the step from it (point
 * r->k recorded already). Returns one of K_*; r->k, r->row, r->index, r->status say where. */
int frictwin_kernel_run(run *r, int from_step) {
    int code = run_batch(r, from_step);
    if (r->rest_label >= 0) mark(r, r->rest_label);
    return code;
}

static int run_batch(run *r, int from_step) {
    const int64_t deadline = now_ns() + r->budget_ns;
    int64_t k = r->k, row = r->row, failed, count = 0;
    for (;;) {
        if (from_step) {
            const double t = (double)(r->start_ns + k * r->step_ns) / 1e9;
            *(volatile double *)r->t_cell = t;
            int code = step_point(r, k, t);
            if (code != K_PAUSE) {
                r->k = k, r->row = row;
                return code;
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

/* -- a worker thread: batches run while Python hands the previous one to its observers ---- */

typedef struct {
    pthread_t thread;
    pthread_mutex_t lock;
    pthread_cond_t cond;
    run *r;
    int state; /* W_* */
    int from_step, code;
} worker;

enum { W_IDLE, W_ASKED, W_DONE, W_QUIT };

/* the native guard's handlers run on an alternate stack: each of our threads needs its own */
static void *altstack_on(void) {
    stack_t ss = {.ss_sp = malloc(1 << 16), .ss_size = 1 << 16, .ss_flags = 0};
    if (ss.ss_sp) sigaltstack(&ss, NULL);
    return ss.ss_sp;
}

static void altstack_off(void *sp) {
    if (!sp) return;
    stack_t off = {.ss_flags = SS_DISABLE};
    sigaltstack(&off, NULL);
    free(sp);
}

static void *work(void *arg) {
    worker *w = arg;
    void *altstack = altstack_on();
    pthread_mutex_lock(&w->lock);
    for (;;) {
        while (w->state != W_ASKED && w->state != W_QUIT) pthread_cond_wait(&w->cond, &w->lock);
        if (w->state == W_QUIT) break;
        int from_step = w->from_step;
        pthread_mutex_unlock(&w->lock);
        int code = frictwin_kernel_run(w->r, from_step);
        pthread_mutex_lock(&w->lock);
        w->code = code;
        w->state = W_DONE;
        pthread_cond_broadcast(&w->cond);
    }
    pthread_mutex_unlock(&w->lock);
    altstack_off(altstack);
    return NULL;
}

/* Start fn(arg) on a thread that blocks every asynchronous signal (they reach the main thread);
 * 0 when started. */
static int spawn(pthread_t *thread, void *(*fn)(void *), void *arg) {
    sigset_t all, was;
    sigfillset(&all);
    const int synchronous[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT};
    for (size_t i = 0; i < sizeof synchronous / sizeof synchronous[0]; i++) sigdelset(&all, synchronous[i]);
    /* the main thread's stack: 8 MB, and a 1 MB guard (Linux's stack guard gap), so an FMU
     * frame larger than a page that overflows it faults instead of writing over other memory */
    pthread_attr_t attr;
    pthread_attr_init(&attr);
    pthread_attr_setstacksize(&attr, 8u << 20);
    pthread_attr_setguardsize(&attr, 1u << 20);
    pthread_sigmask(SIG_BLOCK, &all, &was);
    int failed = pthread_create(thread, &attr, fn, arg);
    pthread_sigmask(SIG_SETMASK, &was, NULL);
    pthread_attr_destroy(&attr);
    return failed;
}

/* A worker for run r; NULL when no thread can be started. */
worker *frictwin_kernel_worker(run *r) {
    worker *w = calloc(1, sizeof *w);
    if (!w) return NULL;
    w->r = r;
    pthread_mutex_init(&w->lock, NULL);
    pthread_cond_init(&w->cond, NULL);
    if (spawn(&w->thread, work, w)) {
        pthread_mutex_destroy(&w->lock);
        pthread_cond_destroy(&w->cond);
        free(w);
        return NULL;
    }
    return w;
}

/* Start frictwin_kernel_run(r, from_step) on the worker; returns at once. */
void frictwin_kernel_start(worker *w, int from_step) {
    pthread_mutex_lock(&w->lock);
    w->from_step = from_step;
    w->state = W_ASKED;
    pthread_cond_broadcast(&w->cond);
    pthread_mutex_unlock(&w->lock);
}

/* Wait for the started batch; its K_* code. */
int frictwin_kernel_wait(worker *w) {
    pthread_mutex_lock(&w->lock);
    while (w->state == W_ASKED) pthread_cond_wait(&w->cond, &w->lock);
    int code = w->code;
    w->state = W_IDLE;
    pthread_mutex_unlock(&w->lock);
    return code;
}

/* Wait for a started batch, end the thread, free the worker. */
void frictwin_kernel_free(worker *w) {
    if (!w) return;
    pthread_mutex_lock(&w->lock);
    while (w->state == W_ASKED) pthread_cond_wait(&w->cond, &w->lock);
    w->state = W_QUIT;
    pthread_cond_broadcast(&w->cond);
    pthread_mutex_unlock(&w->lock);
    pthread_join(w->thread, NULL);
    pthread_mutex_destroy(&w->lock);
    pthread_cond_destroy(&w->cond);
    free(w);
}

/* -- a pool: the doSteps of a point on several threads ------------------------------------ */

typedef struct {
    pthread_t thread;
    pool *pool;
    int64_t lo, hi;         /* its group: steps[lo, hi) */
    volatile int64_t label; /* the label of the step it is in (-1: none) */
} member;

struct pool {
    run *r;
    int n;                  /* groups: m[0] the calling thread's, m[1 ..] the pool threads' */
    int started;            /* pool threads running */
    member *m;
    int64_t spin;           /* pause iterations a thread spins before it sleeps on the futex */
    _Atomic uint32_t go;    /* one more per point: the pool threads step their groups */
    _Atomic uint32_t left;  /* pool threads not done with the point */
    _Atomic int32_t sleepers, waiting, quit;
    double t;
    int64_t k;              /* the point stepped from, at t */
    int64_t timed;          /* points timed for the balance (BALANCE: balanced) */
    int64_t *cost;          /* each step's nanoseconds over them */
};

enum { BALANCE = 16 }; /* points timed before the groups are balanced by their cost */

/* set by a thread stepping a group, so a crash on it names its own step (on_fatal); static
 * TLS, so reading it in a signal handler allocates nothing */
#define STATIC_TLS __thread __attribute__((tls_model("initial-exec")))
static STATIC_TLS const run *group_run;
static STATIC_TLS int64_t group_label = -1;

static inline void relax(void) {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#elif defined(__aarch64__)
    __asm__ volatile("yield");
#endif
}

static void futex_wait(_Atomic uint32_t *word, uint32_t value) {
    syscall(SYS_futex, word, FUTEX_WAIT_PRIVATE, value, NULL, NULL, 0);
}

static void futex_wake(_Atomic uint32_t *word, int n) { syscall(SYS_futex, word, FUTEX_WAKE_PRIVATE, n, NULL, NULL, 0); }

static void step_group(pool *p, member *m) {
    run *r = p->r;
    const double t = p->t;
    const int64_t k = p->k;
    const bool timing = p->timed < BALANCE;
    group_run = r;
    for (int64_t i = m->lo; i < m->hi; i++) {
        const step *s = &r->steps[i];
        if (s->fmi3 == 2 || (s->every > 1 && k % s->every)) {
            r->statuses[i] = 0;
            continue;
        }
        m->label = group_label = s->label;
        atomic_thread_fence(memory_order_release); /* its label before the marker's (mark_busy) */
        mark(r, s->label);
        const int64_t t0 = timing ? now_ns() : 0;
        r->statuses[i] = s->fmi3 ? ((fmi3_step)s->fn)(s->instance, t, s->h, s->no_set_prior != 0, s->event,
                                                      s->terminate, s->early, s->last)
                                 : ((fmi2_step)s->fn)(s->instance, t, s->h, s->no_set_prior);
        if (timing) p->cost[i] += now_ns() - t0;
    }
    m->label = group_label = -1;
}

/* A thread done with its group while others step theirs names one of those (a hang's call). */
static void mark_busy(pool *p) {
    atomic_thread_fence(memory_order_seq_cst); /* this thread's last mark before it reads the labels */
    for (int j = 0; j < p->n; j++) {
        int64_t label = p->m[j].label;
        if (label >= 0) {
            mark(p->r, label);
            return;
        }
    }
}

static void *pool_work(void *arg) {
    member *m = arg;
    pool *p = m->pool;
    void *altstack = altstack_on();
    uint32_t seen = 0;
    for (;;) {
        uint32_t go;
        for (int64_t spins = 0; (go = atomic_load(&p->go)) == seen;) {
            if (++spins < p->spin) {
                relax();
                continue;
            }
            atomic_fetch_add(&p->sleepers, 1);
            while ((go = atomic_load(&p->go)) == seen) futex_wait(&p->go, seen);
            atomic_fetch_sub(&p->sleepers, 1);
            break;
        }
        seen = go;
        if (atomic_load(&p->quit)) break;
        step_group(p, m);
        mark_busy(p);
        if (atomic_fetch_sub(&p->left, 1) == 1 && atomic_load(&p->waiting)) futex_wake(&p->left, 1);
    }
    altstack_off(altstack);
    return NULL;
}

/* Contiguous groups of about equal cost: by count of the called steps, or by p->cost. */
static void partition(pool *p, bool by_cost) {
    const run *r = p->r;
    double total = 0.0;
    for (int64_t i = 0; i < r->n_steps; i++)
        total += r->steps[i].fmi3 == 2 ? 0.0 : by_cost ? (double)p->cost[i] + 1.0 : 1.0;
    double sum = 0.0;
    int g = 0;
    p->m[0].lo = 0;
    for (int64_t i = 0; i < r->n_steps && g < p->n - 1; i++) {
        double cost = r->steps[i].fmi3 == 2 ? 0.0 : by_cost ? (double)p->cost[i] + 1.0 : 1.0;
        double cut = total * (g + 1) / p->n;
        if (sum + cost / 2 > cut && i > p->m[g].lo) { /* step i starts the next group */
            p->m[g].hi = p->m[g + 1].lo = i;
            g++;
        }
        sum += cost;
    }
    for (; g < p->n - 1; g++) p->m[g].hi = p->m[g + 1].lo = r->n_steps;
    p->m[p->n - 1].hi = r->n_steps;
}

static int step_parallel(run *r, int64_t k, double t) {
    pool *p = r->pool;
    p->t = t, p->k = k;
    atomic_store(&p->left, (uint32_t)(p->n - 1));
    atomic_fetch_add(&p->go, 1);
    if (atomic_load(&p->sleepers)) futex_wake(&p->go, INT_MAX);
    step_group(p, &p->m[0]);
    if (atomic_load(&p->left)) {
        mark_busy(p);
        uint32_t left;
        for (int64_t spins = 0; (left = atomic_load(&p->left)) != 0;) {
            if (++spins < p->spin) {
                relax();
                continue;
            }
            atomic_store(&p->waiting, 1);
            while ((left = atomic_load(&p->left)) != 0) futex_wait(&p->left, left);
            atomic_store(&p->waiting, 0);
            break;
        }
    }
    if (p->timed < BALANCE && ++p->timed == BALANCE) partition(p, true);
    bool flagged = false;
    for (int64_t i = 0; i < r->n_steps; i++) {
        if (r->statuses[i] > LAST_SUCCESS) {
            r->index = i, r->status = r->statuses[i];
            return K_STEP;
        }
        const step *s = &r->steps[i];
        if (s->fmi3 == 1 && (s->every <= 1 || k % s->every == 0) && *s->terminate) flagged = true;
    }
    return flagged ? K_FLAG : K_PAUSE;
}

static void pool_end(pool *p) {
    atomic_store(&p->quit, 1);
    atomic_fetch_add(&p->go, 1);
    futex_wake(&p->go, INT_MAX);
    for (int j = 1; j <= p->started; j++) pthread_join(p->m[j].thread, NULL);
    free(p->cost);
    free(p->m);
    free(p);
}

/* Step run r's points on n threads (the caller's and n - 1 more), each spinning ``spin`` pause
 * iterations before it sleeps; sets r->pool (NULL when threads cannot be started: one thread).
 * r->statuses must hold r->n_steps cells. Returns the threads stepping. */
int frictwin_kernel_pool(run *r, int n, int64_t spin) {
    r->pool = NULL;
    if (n < 2) return 1;
    pool *p = calloc(1, sizeof *p);
    if (!p) return 1;
    p->r = r, p->n = n, p->spin = spin;
    p->m = calloc((size_t)n, sizeof *p->m);
    p->cost = calloc((size_t)(r->n_steps > 0 ? r->n_steps : 1), sizeof *p->cost);
    if (!p->m || !p->cost) {
        pool_end(p);
        return 1;
    }
    partition(p, false);
    for (int j = 0; j < n; j++) p->m[j].pool = p, p->m[j].label = -1;
    for (int j = 1; j < n; j++) {
        if (spawn(&p->m[j].thread, pool_work, &p->m[j])) {
            pool_end(p);
            return 1;
        }
        p->started = j;
    }
    r->pool = p;
    return n;
}

/* End run r's pool threads (between calls of frictwin_kernel_run). */
void frictwin_kernel_pool_free(run *r) {
    if (r->pool) pool_end(r->pool);
    r->pool = NULL;
}

/* -- crashes on the worker thread wait for the batch being handed over ------------------ */

/* A crash on the worker (an FMU's SIGSEGV, abort ...) while the main thread hands the previous
 * batch to the observers first lets that batch reach the log (up to 60 s), then passes the
 * signal to the handler installed before (the native guard's, which names the call), so the
 * log keeps the samples up to the last flush as it does without a worker. */
static const int FATAL[] = {SIGSEGV, SIGBUS, SIGABRT, SIGFPE, SIGILL};
#define N_FATAL (sizeof FATAL / sizeof FATAL[0])
static struct sigaction before_us[N_FATAL];
static int chained;
static volatile sig_atomic_t holding; /* the main thread is handing a batch over */
static volatile pid_t holder;

static void on_fatal(int sig, siginfo_t *info, void *context) {
    if (group_run && group_label >= 0) mark(group_run, group_label); /* a point's group on this thread */
    if (holding && (pid_t)syscall(SYS_gettid) != holder) {
        struct timespec ms = {0, 1000000};
        for (int i = 0; i < 60000 && holding; i++) nanosleep(&ms, NULL);
    }
    for (size_t i = 0; i < N_FATAL; i++) {
        if (FATAL[i] != sig) continue;
        struct sigaction *prev = &before_us[i];
        sigaction(sig, prev, NULL);
        if ((prev->sa_flags & SA_SIGINFO) && prev->sa_sigaction) {
            prev->sa_sigaction(sig, info, context);
        } else if (prev->sa_handler != SIG_DFL && prev->sa_handler != SIG_IGN) {
            prev->sa_handler(sig);
        } else {
            raise(sig);
        }
    }
}

/* Put our handlers in front of the current ones (1), or put those back (0). */
int frictwin_kernel_chain(int on) {
    if (on && !chained) {
        struct sigaction sa;
        memset(&sa, 0, sizeof sa);
        sa.sa_sigaction = on_fatal;
        sa.sa_flags = SA_SIGINFO | SA_NODEFER | SA_ONSTACK;
        sigemptyset(&sa.sa_mask);
        for (size_t i = 0; i < N_FATAL; i++) {
            if (sigaction(FATAL[i], &sa, &before_us[i]) != 0) return -1;
        }
        chained = 1;
    } else if (!on && chained) {
        for (size_t i = 0; i < N_FATAL; i++) sigaction(FATAL[i], &before_us[i], NULL);
        chained = 0;
    }
    return 0;
}

/* The calling thread hands a batch to the observers (1) or has done so (0). */
void frictwin_kernel_hold(int on) {
    if (on) holder = (pid_t)syscall(SYS_gettid);
    holding = on;
}

/* The version of this interface, checked by the loader. */
int frictwin_kernel_version(void) { return 5; }
