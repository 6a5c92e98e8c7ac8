/* frictwin table FMU: reading resources/table.cfg and table.csv, sampling (see ft_table.h). */
#include "ft_table.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *TYPE_NAMES[FT_NTYPES] = {"Float64", "Float32", "Int8",   "UInt8",  "Int16",   "UInt16",
                                            "Int32",   "UInt32",  "Int64",  "UInt64", "Boolean", "Enumeration"};
static const int64_t INT_LO[FT_NTYPES] = {0, 0, -128, 0, -32768, 0, INT32_MIN, 0, INT64_MIN, 0, 0, INT64_MIN};
static const int64_t INT_HI[FT_NTYPES] = {0, 0, 127, 255, 32767, 65535, INT32_MAX, UINT32_MAX, INT64_MAX, 0, 1,
                                          INT64_MAX};

static int fail(FtTable *t, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(t->error, sizeof t->error, format, args);
    va_end(args);
    return -1;
}

int ft_is_float(int type) { return type == FT_FLOAT64 || type == FT_FLOAT32; }

int ft_fmi2_kind(int type) { return ft_is_float(type) ? 0 : type == FT_BOOLEAN ? 2 : 1; }

int64_t ft_ns(double seconds) { return (int64_t)llround(seconds * 1e9); }

/* the whole file, NUL-terminated; NULL (t->error set) if it cannot be read */
static char *read_file(FtTable *t, const char *dir, const char *name) {
    char path[4096];
    size_t n = strlen(dir);
    FILE *f;
    long size;
    char *text;
    snprintf(path, sizeof path, "%s%s%s", dir, n && dir[n - 1] == '/' ? "" : "/", name);
    f = fopen(path, "rb");
    if (!f) {
        fail(t, "cannot open %s: %s", path, strerror(errno));
        return NULL;
    }
    if (fseek(f, 0, SEEK_END) != 0 || (size = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        fclose(f);
        fail(t, "cannot read %s", path);
        return NULL;
    }
    text = (char *)malloc((size_t)size + 1);
    if (!text || fread(text, 1, (size_t)size, f) != (size_t)size) {
        free(text);
        fclose(f);
        fail(t, "cannot read %s", path);
        return NULL;
    }
    fclose(f);
    text[size] = '\0';
    return text;
}

/* the next line of *cursor (its end replaced by NUL, a CR dropped), NULL at the end */
static char *next_line(char **cursor) {
    char *line = *cursor, *end;
    if (!line || !*line) return NULL;
    end = strchr(line, '\n');
    if (end) {
        *end = '\0';
        *cursor = end + 1;
    } else {
        *cursor = line + strlen(line);
    }
    end = line + strlen(line);
    if (end > line && end[-1] == '\r') end[-1] = '\0';
    return line;
}

static int parse_config(FtTable *t, char *text) {
    char *cursor = text, *line;
    size_t cap = 16;
    line = next_line(&cursor);
    if (!line || strlen(line) >= sizeof t->token) return fail(t, "table.cfg: no instantiation token on line 1");
    strcpy(t->token, line);
    line = next_line(&cursor);
    if (!line || (strcmp(line, "linear") != 0 && strcmp(line, "hold") != 0))
        return fail(t, "table.cfg: line 2 must be 'linear' or 'hold'");
    t->linear = strcmp(line, "linear") == 0;
    t->types = (int *)malloc(cap * sizeof *t->types);
    if (!t->types) return fail(t, "out of memory");
    while ((line = next_line(&cursor)) != NULL) {
        int k;
        if (!*line) continue;
        for (k = 0; k < FT_NTYPES && strcmp(line, TYPE_NAMES[k]) != 0; k++) {
        }
        if (k == FT_NTYPES) return fail(t, "table.cfg: unknown column type '%s'", line);
        if (t->cols == cap) {
            int *more = (int *)realloc(t->types, 2 * cap * sizeof *t->types);
            if (!more) return fail(t, "out of memory");
            t->types = more;
            cap *= 2;
        }
        t->types[t->cols++] = k;
    }
    return t->cols ? 0 : fail(t, "table.cfg: no column types");
}

/* a time in seconds, decimal, to integer ns exactly (an exponent: through double) */
static int parse_time(const char *s, char **end, int64_t *out) {
    const char *p = s;
    int negative = 0, digits = 0, i;
    int64_t whole = 0, fraction = 0, scale = 100000000;
    if (*p == '+' || *p == '-') negative = *p++ == '-';
    for (; *p >= '0' && *p <= '9'; p++, digits++) {
        if (whole > (INT64_MAX / 1000000000 - 9) / 10) return -1;
        whole = whole * 10 + (*p - '0');
    }
    if (*p == '.') {
        for (p++, i = 0; *p >= '0' && *p <= '9'; p++, i++, digits++) {
            if (i < 9) {
                fraction += (*p - '0') * scale;
                scale /= 10;
            } else if (i == 9 && *p >= '5') {
                fraction += 1; /* the tenth digit rounds (frictwin writes at most nine) */
            }
        }
    }
    if (!digits) return -1;
    if (*p == 'e' || *p == 'E') {
        double value = strtod(s, end);
        if (*end == s || !isfinite(value)) return -1;
        *out = ft_ns(value);
        return 0;
    }
    *end = (char *)p;
    *out = (negative ? -1 : 1) * (whole * 1000000000 + fraction);
    return 0;
}

static int parse_value(FtTable *t, int type, const char *s, char **end, double *real, int64_t *integer) {
    errno = 0;
    if (ft_is_float(type)) {
        *real = strtod(s, end);
        if (type == FT_FLOAT32) *real = (double)(float)*real;
        return *end == s || !isfinite(*real) ? -1 : 0;
    }
    if (type == FT_BOOLEAN && (strncmp(s, "true", 4) == 0 || strncmp(s, "false", 5) == 0)) {
        *integer = s[0] == 't';
        *end = (char *)s + (s[0] == 't' ? 4 : 5);
        return 0;
    }
    if (type == FT_UINT64) {
        unsigned long long value = strtoull(s, end, 10);
        *integer = (int64_t)value; /* the bits */
        return *end == s || errno == ERANGE || *s == '-' ? -1 : 0;
    }
    *integer = (int64_t)strtoll(s, end, 10);
    (void)t;
    return *end == s || errno == ERANGE || *integer < INT_LO[type] || *integer > INT_HI[type] ? -1 : 0;
}

static int parse_rows(FtTable *t, char *text) {
    char *cursor = text, *line;
    size_t cap = 1024, row = 0, lineno = 1;
    if (!next_line(&cursor)) return fail(t, "table.csv: no header line");
    t->times = (int64_t *)malloc(cap * sizeof *t->times);
    t->reals = (double *)malloc(cap * t->cols * sizeof *t->reals);
    t->ints = (int64_t *)malloc(cap * t->cols * sizeof *t->ints);
    if (!t->times || !t->reals || !t->ints) return fail(t, "out of memory");
    while ((line = next_line(&cursor)) != NULL) {
        char *p = line, *end;
        size_t c;
        lineno++;
        if (!*line) continue;
        if (row == cap) {
            int64_t *times = (int64_t *)realloc(t->times, 2 * cap * sizeof *t->times);
            double *reals = (double *)realloc(t->reals, 2 * cap * t->cols * sizeof *t->reals);
            int64_t *ints = (int64_t *)realloc(t->ints, 2 * cap * t->cols * sizeof *t->ints);
            if (times) t->times = times;
            if (reals) t->reals = reals;
            if (ints) t->ints = ints;
            if (!times || !reals || !ints) return fail(t, "out of memory");
            cap *= 2;
        }
        if (parse_time(p, &end, &t->times[row]) != 0 || *end != ',')
            return fail(t, "table.csv: line %lu: the time is not a number", (unsigned long)lineno);
        if (row && t->times[row] < t->times[row - 1])
            return fail(t, "table.csv: line %lu: the time decreases", (unsigned long)lineno);
        for (c = 0; c < t->cols; c++) {
            size_t k = row * t->cols + c;
            p = end + 1;
            t->reals[k] = 0.0;
            t->ints[k] = 0;
            if (parse_value(t, t->types[c], p, &end, &t->reals[k], &t->ints[k]) != 0 ||
                (*end != (c + 1 < t->cols ? ',' : '\0')))
                return fail(t, "table.csv: line %lu, column %lu: not a %s", (unsigned long)lineno,
                            (unsigned long)c + 2, TYPE_NAMES[t->types[c]]);
        }
        row++;
    }
    t->rows = row;
    return row ? 0 : fail(t, "table.csv: no data rows");
}

int ft_load(FtTable *t, const char *resources_dir) {
    char *text;
    int status;
    memset(t, 0, sizeof *t);
    if (!(text = read_file(t, resources_dir, "table.cfg"))) return -1;
    status = parse_config(t, text);
    free(text);
    if (status != 0) return -1;
    if (!(text = read_file(t, resources_dir, "table.csv"))) return -1;
    status = parse_rows(t, text);
    free(text);
    if (status != 0) return -1;
    t->real_now = (double *)calloc(t->cols, sizeof *t->real_now);
    t->int_now = (int64_t *)calloc(t->cols, sizeof *t->int_now);
    if (!t->real_now || !t->int_now) return fail(t, "out of memory");
    return ft_sample(t, t->times[0]);
}

int ft_covers(FtTable *t, int64_t start_ns, int64_t stop_ns) {
    if (start_ns < t->times[0] || (stop_ns >= start_ns && stop_ns > t->times[t->rows - 1]))
        return fail(t, "the table covers %.9g .. %.9g s, not the experiment's %.9g .. %.9g s", t->times[0] / 1e9,
                    t->times[t->rows - 1] / 1e9, start_ns / 1e9, stop_ns / 1e9);
    return 0;
}

int ft_sample(FtTable *t, int64_t ns) {
    size_t lo = 0, hi = t->rows, i, j, c;
    int at;
    while (lo < hi) { /* the first row after ns */
        size_t mid = lo + (hi - lo) / 2;
        if (t->times[mid] <= ns)
            lo = mid + 1;
        else
            hi = mid;
    }
    if (lo == 0 || ns > t->times[t->rows - 1])
        return fail(t, "t = %.9g s is outside the table's times (%.9g .. %.9g s)", ns / 1e9, t->times[0] / 1e9,
                    t->times[t->rows - 1] / 1e9);
    i = lo - 1;
    j = i + 1 < t->rows ? i + 1 : i;
    at = t->times[i] == ns;
    for (c = 0; c < t->cols; c++) {
        double v0 = t->reals[i * t->cols + c];
        if (ft_is_float(t->types[c]) && t->linear && !at) {
            double span = (double)(t->times[j] - t->times[i]);
            double w0 = (double)(t->times[j] - ns) / span, w1 = (double)(ns - t->times[i]) / span;
            double v = w0 * v0 + w1 * t->reals[j * t->cols + c];
            t->real_now[c] = t->types[c] == FT_FLOAT32 ? (double)(float)v : v;
        } else {
            t->real_now[c] = v0;
        }
        t->int_now[c] = t->ints[i * t->cols + c];
    }
    t->now_ns = ns;
    return 0;
}

void ft_free(FtTable *t) {
    free(t->types);
    free(t->times);
    free(t->reals);
    free(t->ints);
    free(t->real_now);
    free(t->int_now);
    memset(t, 0, sizeof *t);
}
