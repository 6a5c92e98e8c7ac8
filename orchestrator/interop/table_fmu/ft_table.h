/* frictwin table FMU: an input table read from resources/ and sampled at integer nanoseconds.
 *
 * resources/table.cfg: line 1 the instantiation token, line 2 "linear" or "hold", then one FMI
 * 3.0 type name per column (Float64, Float32, Int8 ... UInt64, Boolean, Enumeration).
 * resources/table.csv: a header line, then rows "time,value,...": the time in seconds (a
 * decimal, read to the nanosecond exactly), values as C literals (Booleans 0/1 or true/false).
 *
 * Sampling at t (ns) uses the last row at or before t (at an event time, the right limit);
 * under "linear" a Float column is w0*v0 + w1*v1 between that row and the next, w0 and w1 one
 * division each of the integer nanoseconds (exactly as orchestrator/cosim/tables/table.py computes
 * it), and every other column holds the row's value. Column c has value reference c + 1.
 */
#ifndef FT_TABLE_H
#define FT_TABLE_H

#include <stddef.h>
#include <stdint.h>

typedef enum {
    FT_FLOAT64,
    FT_FLOAT32,
    FT_INT8,
    FT_UINT8,
    FT_INT16,
    FT_UINT16,
    FT_INT32,
    FT_UINT32,
    FT_INT64,
    FT_UINT64,
    FT_BOOLEAN,
    FT_ENUMERATION,
    FT_NTYPES
} FtType;

#define FT_ERROR_SIZE 512

typedef struct {
    size_t rows, cols;
    int linear;
    char token[128];
    int *types;        /* per column */
    int64_t *times;    /* per row, ns */
    double *reals;     /* rows x cols: the Float columns */
    int64_t *ints;     /* rows x cols: integer and Boolean columns (UInt64 as its bits) */
    double *real_now;  /* per column: the values at now_ns */
    int64_t *int_now;
    int64_t now_ns;
    char error[FT_ERROR_SIZE];
} FtTable;

/* read resources_dir/table.cfg and table.csv; 0 on success, else -1 with t->error set */
int ft_load(FtTable *t, const char *resources_dir);
/* the values at ns into real_now/int_now; -1 (t->error set) outside the table's times */
int ft_sample(FtTable *t, int64_t ns);
/* 0 when the table covers [start_ns, stop_ns] (stop_ns < start_ns: no stop), else -1 */
int ft_covers(FtTable *t, int64_t start_ns, int64_t stop_ns);
void ft_free(FtTable *t);
/* seconds to the nearest nanosecond */
int64_t ft_ns(double seconds);
int ft_is_float(int type);
/* FMI 2.0 type: 0 Real, 1 Integer, 2 Boolean */
int ft_fmi2_kind(int type);

#endif
