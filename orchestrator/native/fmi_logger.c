/* The FMI 1.0 / 2.0 logger frictwin hands to FMUs: formats the variadic message safely and
 * passes it, with its instance name, status and category, to one sink (the Python router).
 *
 * FMUs call it with NULL strings, lone or unknown '%' conversions and '%n': such a message
 * is passed on as it is written, never formatted, so it cannot make vsnprintf read or write
 * through arguments that were never passed. A message longer than the buffer is cut. */
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#define MESSAGE_BYTES 4096

typedef void (*frictwin_log_sink)(void *env, const char *instance, int status, const char *category,
                                  const char *message);

static frictwin_log_sink sink;

void frictwin_logger_sink(frictwin_log_sink s) { sink = s; }

/* Whether every '%' of ``format`` starts a conversion vsnprintf handles without harm: flags,
 * width, precision, length, then one of "diouxXeEfFgGaAcsp%" (no '%n', no '*' taking an int). */
static int formattable(const char *format) {
    for (const char *p = strchr(format, '%'); p != NULL; p = strchr(p, '%')) {
        p++;
        if (*p == '%') {
            p++;
            continue;
        }
        p += strspn(p, "-+ #0");
        p += strspn(p, "0123456789");
        if (*p == '.') p += 1 + strspn(p + 1, "0123456789");
        p += strspn(p, "hlLqjzt");
        if (*p == '\0' || strchr("diouxXeEfFgGaAcsp", *p) == NULL) return 0;
        p++;
    }
    return 1;
}

void frictwin_fmi_logger(void *env, const char *instance, int status, const char *category, const char *message,
                         ...) {
    char text[MESSAGE_BYTES];
    if (sink == NULL) return;
    if (message == NULL) {
        sink(env, instance, status, category, "");
        return;
    }
    if (formattable(message)) {
        va_list args;
        va_start(args, message);
        vsnprintf(text, sizeof text, message, args);
        va_end(args);
    } else {
        strncpy(text, message, sizeof text - 1);
        text[sizeof text - 1] = '\0';
    }
    sink(env, instance, status, category, text);
}
