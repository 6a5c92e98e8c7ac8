/* frictwin's native guard: names the FMU call under way when an FMU crashes the process.
 *
 * The master writes a "current call" marker before every FMI call: an array of integer
 * cells (uint8 or int64; cells[0] = the index of a label, 0 = no FMU call under way), which
 * the Python loop writes today and a C stepping kernel will write later. This library keeps
 * the labels ("instance 'sensor' (Sensor): fmi2DoStep in the step from t="), a pointer to
 * the master's time cells, and a note (where the log is). Its handlers:
 *
 *  - SIGSEGV, SIGBUS, SIGABRT, SIGFPE, SIGILL: one line on stderr naming the signal, the
 *    label and the time, then the previous handler is restored and the signal raised again
 *    (the process dies of it, as it would have without the guard);
 *  - exit() called while an FMU call is under way (an FMU that exits): a callback (the
 *    master finishes the log), or the line alone without one, then _exit(1).
 *
 * Only async-signal-safe calls are made in the signal handler (write, sigaction, raise);
 * the labels are copied when registered, never in the handler.
 */
#define _GNU_SOURCE
#include <signal.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

enum { TIME_NONE = 0, TIME_T = 1, TIME_T_PLUS_H = 2 };

typedef void (*exit_callback)(int status);

static volatile void *marker;          /* the master's marker cells, or NULL */
static int marker_width;               /* bytes per cell: 1 (uint8) or 8 (int64) */
static const volatile double *t_cell;  /* the time of the step under way */
static const volatile double *h_cell;  /* the step size */
static char **labels;                  /* labels[i], i >= 1 */
static int *kinds;                     /* how labels[i] is followed by the time */
static int64_t n_labels = 1, capacity;
static char note[2048];
static exit_callback on_exit_callback;
static int installed;

static const int SIGNALS[] = {SIGSEGV, SIGBUS, SIGABRT, SIGFPE, SIGILL};
#define N_SIGNALS (sizeof SIGNALS / sizeof SIGNALS[0])
static struct sigaction previous[N_SIGNALS];
static char *alt_stack;

/* -- formatting without stdio (async-signal-safe) ------------------------------------ */

static void put(const char *text) {
    size_t n = strlen(text);
    while (n > 0) {
        ssize_t w = write(STDERR_FILENO, text, n);
        if (w <= 0) return;
        text += w;
        n -= (size_t)w;
    }
}

static void put_int(int64_t value) {
    char buf[24];
    int i = sizeof buf - 1;
    uint64_t u = value < 0 ? (uint64_t)(-(value + 1)) + 1 : (uint64_t)value;
    buf[i] = '\0';
    do {
        buf[--i] = (char)('0' + u % 10);
        u /= 10;
    } while (u && i > 1);
    if (value < 0) buf[--i] = '-';
    put(buf + i);
}

/* seconds with up to 9 decimals (the master's nanosecond time base), trailing zeros dropped */
static void put_seconds(double t) {
    double scaled = t * 1e9;
    if (!(scaled > -9.2e18 && scaled < 9.2e18)) {
        put("?");
        return;
    }
    int64_t ns = (int64_t)(scaled + (scaled >= 0 ? 0.5 : -0.5));
    if (ns < 0) {
        put("-");
        ns = -ns;
    }
    put_int(ns / 1000000000);
    int64_t frac = ns % 1000000000;
    if (frac) {
        char digits[11] = ".000000000";
        for (int i = 9; i >= 1; i--) {
            digits[i] = (char)('0' + frac % 10);
            frac /= 10;
        }
        int end = 9;
        while (digits[end] == '0') digits[end--] = '\0';
        put(digits);
    }
}

static const char *signal_name(int sig) {
    switch (sig) {
        case SIGSEGV: return "SIGSEGV (segmentation fault)";
        case SIGBUS: return "SIGBUS (bus error)";
        case SIGABRT: return "SIGABRT (abort)";
        case SIGFPE: return "SIGFPE (arithmetic exception)";
        case SIGILL: return "SIGILL (illegal instruction)";
        default: return "a fatal signal";
    }
}

/* the label index in the first cell (0: no FMU call under way) */
static int64_t current(void) {
    if (!marker) return 0;
    return marker_width == 1 ? (int64_t)((volatile uint8_t *)marker)[0] : ((volatile int64_t *)marker)[0];
}

/* " in <the label of the call under way> <its time>", or " outside any FMU call" */
static void put_call(void) {
    int64_t id = current();
    if (id <= 0 || id >= n_labels) {
        put(" outside any FMU call");
        return;
    }
    put(" in ");
    put(labels[id]);
    if (kinds[id] != TIME_NONE && t_cell) {
        double t = *t_cell + (kinds[id] == TIME_T_PLUS_H && h_cell ? *h_cell : 0.0);
        put_seconds(t);
        put(" s");
    }
}

/* -- handlers --------------------------------------------------------------------------- */

static void on_fatal(int sig, siginfo_t *info, void *context) {
    (void)info;
    (void)context;
    put("frictwin: fatal: ");
    put(signal_name(sig));
    put_call();
    if (note[0]) {
        put("; ");
        put(note);
    }
    put("\n");
    for (size_t i = 0; i < N_SIGNALS; i++) {
        if (SIGNALS[i] == sig) sigaction(sig, &previous[i], NULL);
    }
    raise(sig); /* SA_NODEFER: delivered now, to the previous handler (by default: death) */
}

static void on_process_exit(int status, void *arg) {
    (void)arg;
    int64_t id = current();
    if (!installed || id <= 0 || id >= n_labels) return; /* an ordinary exit */
    if (on_exit_callback) {
        on_exit_callback(status); /* the master finishes the log and says so */
    } else {
        put("frictwin: fatal: exit(");
        put_int(status);
        put(") called");
        put_call();
        if (note[0]) {
            put("; ");
            put(note);
        }
        put("\n");
    }
    _exit(1);
}

/* -- the interface (ctypes) ---------------------------------------------------------------- */

/* Install the handlers (once per process); 0 on success. */
int frictwin_guard_install(void) {
    static int exit_registered;
    if (installed) return 0;
    stack_t current;
    if (!alt_stack && sigaltstack(NULL, &current) == 0 && (current.ss_flags & SS_DISABLE)) {
        size_t size = 1 << 16; /* a stack overflow in an FMU still reaches the handler */
        alt_stack = malloc(size);
        if (alt_stack) {
            stack_t ss = {.ss_sp = alt_stack, .ss_size = size, .ss_flags = 0};
            sigaltstack(&ss, NULL);
        }
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_sigaction = on_fatal;
    sa.sa_flags = SA_SIGINFO | SA_NODEFER | SA_ONSTACK;
    sigemptyset(&sa.sa_mask);
    for (size_t i = 0; i < N_SIGNALS; i++) {
        if (sigaction(SIGNALS[i], &sa, &previous[i]) != 0) return -1;
    }
    if (!exit_registered && on_exit(on_process_exit, NULL) == 0) exit_registered = 1;
    installed = 1;
    return 0;
}

/* Restore the handlers found at install. */
void frictwin_guard_uninstall(void) {
    if (!installed) return;
    for (size_t i = 0; i < N_SIGNALS; i++) sigaction(SIGNALS[i], &previous[i], NULL);
    installed = 0;
}

/* Watch a run's marker cells (``width`` bytes each: 1 or 8) and time cells (any may be NULL). */
void frictwin_guard_watch(void *cells, int width, const double *t, const double *h) {
    marker = cells;
    marker_width = width;
    t_cell = t;
    h_cell = h;
}

/* What a crash message ends with (where the log is); NULL: nothing. */
void frictwin_guard_note(const char *text) {
    strncpy(note, text ? text : "", sizeof note - 1);
    note[sizeof note - 1] = '\0';
}

/* Forget every label. */
void frictwin_guard_clear_labels(void) {
    for (int64_t i = 1; i < n_labels; i++) free(labels[i]);
    n_labels = 1;
}

/* Add a label; returns its index (>= 1), or -1 when out of memory. */
int64_t frictwin_guard_label(const char *text, int kind) {
    if (n_labels >= capacity) {
        int64_t wanted = capacity ? 2 * capacity : 256;
        char **more = realloc(labels, (size_t)wanted * sizeof *labels);
        if (!more) return -1;
        labels = more;
        int *more_kinds = realloc(kinds, (size_t)wanted * sizeof *kinds);
        if (!more_kinds) return -1;
        kinds = more_kinds;
        capacity = wanted;
    }
    char *copy = strdup(text);
    if (!copy) return -1;
    labels[n_labels] = copy;
    kinds[n_labels] = kind;
    return n_labels++;
}

/* The function called when an FMU calls exit() during its call (NULL: none). */
void frictwin_guard_on_exit(exit_callback callback) { on_exit_callback = callback; }

/* The version of this interface, checked by the loader. */
int frictwin_guard_version(void) { return 3; }
