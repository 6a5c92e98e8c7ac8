/* The inner loops of the study metrics (orchestrator/studies/metrics.py, spectra.py), loaded
 * with ctypes by orchestrator/studies/native.py. Each function gives the bits of the numpy
 * code it replaces (the numpy code runs when this library is not built): the same operations
 * in the same order, no fused multiply-adds (-ffp-contract=off), reductions whose result does
 * not depend on their order (max, order statistics) or in numpy's order (its pairwise sums);
 * tanh and the FFT are left to numpy and scipy.
 * Arrays are contiguous float64; complex arrays interleave real and imaginary parts. */
#include <math.h>
#include <stdint.h>

int frictwin_metrics_version(void) { return 2; }

/* (λmin, λmax) of (1/span) ∫_{t−span}^{t} φφᵀ ds at the samples first … stop − 1 of t, written
 * to lam_min[i − first], lam_max[i − first] (NaN where t[i] − t[0] < span − 1e-9). φ = (phi1,
 * phi2) holds the samples lo … stop − 1, lo the first sample of the first window; the
 * trapezoidal rule's cumulative sums start there. cum: room for 3 (stop − lo) values. */
void frictwin_excitation(const double *t, const double *phi1, const double *phi2, int64_t lo, int64_t first,
                         int64_t stop, double span, double *cum, double *lam_min, double *lam_max) {
    const int64_t m = stop - lo;
    double *ca = cum, *cb = cum + m, *cc = cum + 2 * m;
    if (m <= 0 || first >= stop)
        return;
    ca[0] = cb[0] = cc[0] = 0.0;
    double f1 = phi1[0] * phi1[0], f2 = phi1[0] * phi2[0], f3 = phi2[0] * phi2[0];
    for (int64_t j = 1; j < m; j++) {
        const double dt = t[lo + j] - t[lo + j - 1];
        const double g1 = phi1[j] * phi1[j], g2 = phi1[j] * phi2[j], g3 = phi2[j] * phi2[j];
        const double d1 = 0.5 * (g1 + f1) * dt, d2 = 0.5 * (g2 + f2) * dt, d3 = 0.5 * (g3 + f3) * dt;
        ca[j] = j == 1 ? d1 : ca[j - 1] + d1; /* numpy's cumsum starts from its first term */
        cb[j] = j == 1 ? d2 : cb[j - 1] + d2;
        cc[j] = j == 1 ? d3 : cc[j - 1] + d3;
        f1 = g1, f2 = g2, f3 = g3;
    }
    int64_t s = lo; /* the first sample at or after t[i] − span − 1e-9 (both move forward) */
    for (int64_t i = first; i < stop; i++) {
        const double q = t[i] - span - 1e-9;
        while (s < stop && t[s] < q)
            s++;
        if (!(t[i] - t[0] >= span - 1e-9)) {
            lam_min[i - first] = lam_max[i - first] = NAN;
            continue;
        }
        const double a = (ca[i - lo] - ca[s - lo]) / span, b = (cb[i - lo] - cb[s - lo]) / span,
                     c = (cc[i - lo] - cc[s - lo]) / span;
        const double top = (a + c) / 2 + hypot((a - c) / 2, b);
        const double bottom = top > 0 ? (a * c - b * b) / top : 0.0; /* det/λmax */
        lam_min[i - first] = (bottom >= 0.0 || isnan(bottom)) ? bottom : 0.0; /* np.maximum(bottom, 0) */
        lam_max[i - first] = top;
    }
}

static double median3(double a, double b, double c) {
    return a < b ? (b < c ? b : (a < c ? c : a)) : (a < c ? a : (b < c ? c : b));
}

/* Rearranges a[0 … n − 1] (no NaN) so that a[k] is the value of rank k, nothing before it larger,
 * nothing after it smaller: Hoare's selection (many equal values, such as a run's steps, split
 * evenly), the pivot the median of three values of the range. */
static void select_rank(double *a, int64_t n, int64_t k) {
    int64_t lo = 0, hi = n - 1;
    while (lo < hi) {
        const double pivot = median3(a[lo], a[lo + (hi - lo) / 2], a[hi]);
        int64_t i = lo, j = hi;
        do {
            while (a[i] < pivot)
                i++;
            while (pivot < a[j])
                j--;
            if (i <= j) {
                const double v = a[i];
                a[i++] = a[j], a[j--] = v;
            }
        } while (i <= j);
        if (j < k)
            lo = i;
        if (k < i)
            hi = j;
    }
}

/* np.median of a[0 … n − 1] (finite values, n > 0), rearranging a: the middle value, or the
 * mean of the two middle ones as numpy computes it, (low + high) / 2. */
static double median_of(double *a, int64_t n) {
    const int64_t k = n / 2;
    select_rank(a, n, k);
    if (n % 2)
        return a[k];
    double low = a[0];
    for (int64_t i = 1; i < k; i++)
        low = a[i] > low ? a[i] : low;
    return (low + a[k]) / 2.0;
}

/* out[0]: the median of the finite λmin; out[1]: the median of the finite λmin/λmax (where
 * λmax > 0) at those samples; NaN when there is none. scratch: room for 2n values. */
void frictwin_excitation_medians(const double *lam_min, const double *lam_max, int64_t n, double *scratch,
                                 double *out) {
    double *mins = scratch, *ratios = scratch + n;
    int64_t k = 0, r = 0;
    for (int64_t i = 0; i < n; i++) {
        if (!isfinite(lam_min[i]))
            continue;
        mins[k++] = lam_min[i];
        const double ratio = lam_max[i] > 0 ? lam_min[i] / lam_max[i] : NAN;
        if (isfinite(ratio))
            ratios[r++] = ratio;
    }
    out[0] = k ? median_of(mins, k) : NAN;
    out[1] = r ? median_of(ratios, r) : NAN;
}

/* np.median(np.diff(t)) of n >= 2 times. scratch: room for n − 1 values. */
double frictwin_median_step(const double *t, int64_t n, double *scratch) {
    for (int64_t i = 1; i < n; i++)
        scratch[i - 1] = t[i] - t[i - 1];
    return median_of(scratch, n - 1);
}

/* numpy's pairwise summation (np.sum, np.mean's sum) of a contiguous float64 array, with its
 * bits: 8 accumulators over blocks of up to 128 values, halves (at a multiple of 8) above.
 * tests/studies/test_metrics_native.py checks frictwin_sum against np.sum. */
static double pairwise(const double *a, int64_t n) {
    if (n < 8) {
        double res = 0.0;
        for (int64_t i = 0; i < n; i++)
            res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8];
        for (int j = 0; j < 8; j++)
            r[j] = a[j];
        int64_t i = 8;
        for (; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++)
                r[j] += a[i + j];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++)
            res += a[i];
        return res;
    }
    int64_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise(a, n2) + pairwise(a + n2, n - n2);
}

/* np.sum's result: the reduction adds the pairwise sum to 0.0. */
double frictwin_sum(const double *a, int64_t n) { return 0.0 + pairwise(a, n); }

/* The chattering rows made ready for their transforms (metrics.high_frequency_fractions): each of
 * the k rows (n values) has its mean removed (np.mean), is multiplied by the window, scaled by its
 * largest |value| and then by its norm (the square root of the sum of its squares, np.sum); the
 * rows are packed two per complex row of z (real, imaginary; a last one alone with imaginary 0).
 * status[i]: 0 packed, 1 a row of zeros (no transform), 2 a value not finite. Returns the number
 * of complex rows. scratch: room for n values. */
int64_t frictwin_chatter_pack(const double *const *rows, int64_t k, int64_t n, const double *window, int32_t *status,
                              double *z, double *scratch) {
    int64_t live = 0;
    for (int64_t i = 0; i < k; i++) {
        const double *x = rows[i];
        const double mean = frictwin_sum(x, n) / (double)n;
        double top = 0.0;
        int finite = 1;
        double *row = z + 2 * n * (live / 2) + (live % 2); /* every other double: its real or imaginary parts */
        for (int64_t j = 0; j < n; j++) {
            const double v = (x[j] - mean) * window[j];
            row[2 * j] = v;
            finite &= isfinite(v) != 0;
            const double a = fabs(v);
            top = a > top ? a : top;
        }
        if (!finite || !(top > 0)) {
            status[i] = finite ? 1 : 2;
            continue;
        }
        for (int64_t j = 0; j < n; j++) {
            const double u = row[2 * j] / top;
            row[2 * j] = u;
            scratch[j] = u * u;
        }
        const double norm = sqrt(frictwin_sum(scratch, n));
        for (int64_t j = 0; j < n; j++)
            row[2 * j] = row[2 * j] / norm;
        status[i] = 0;
        live++;
    }
    if (live % 2) { /* a row alone: imaginary parts 0 */
        double *row = z + 2 * n * (live / 2) + 1;
        for (int64_t j = 0; j < n; j++)
            row[2 * j] = 0.0;
    }
    return (live + 1) / 2;
}

/* One-sided power (every bin but DC, and Nyquist for an even n, doubled) of a row at bins
 * 0 … half − 1 into p, then the fraction of its sum at bins >= first_high (0 when the sum is 0). */
static double fraction_of(double *p, int64_t n, int64_t half, int64_t first_high) {
    for (int64_t k = 1; k <= n - half; k++)
        p[k] = p[k] * 2;
    const double total = frictwin_sum(p, half);
    if (!(total > 0))
        return 0.0;
    return frictwin_sum(p + first_high, half - first_high) / total;
}

/* The power fractions above bin first_high of the rows packed by frictwin_chatter_pack (live of
 * them), from the DFTs of its complex rows (spectra[c], n values each), into out[0 … live − 1]:
 * |X_k|² = |s_k + conj s_{n−k}|² / 4 and |Y_k|² = |s_k − conj s_{n−k}|² / 4 of a pair, |s_k|² of a
 * row alone. scratch: room for 2 (n / 2 + 1) values. */
void frictwin_chatter_fractions(const double *const *spectra, int64_t live, int64_t n, int64_t first_high,
                                double *scratch, double *out) {
    const int64_t half = n / 2 + 1;
    double *px = scratch, *py = scratch + half;
    for (int64_t c = 0; 2 * c < live; c++) {
        const double *s = spectra[c];
        const int paired = 2 * c + 1 < live;
        for (int64_t k = 0; k < half; k++) {
            const double re = s[2 * k], im = s[2 * k + 1];
            if (!paired) {
                px[k] = re * re + im * im;
                continue;
            }
            const int64_t j = k ? n - k : 0;
            const double mr = s[2 * j], mi = -s[2 * j + 1];
            const double ar = re + mr, ai = im + mi, br = re - mr, bi = im - mi;
            px[k] = (ar * ar + ai * ai) / 4;
            py[k] = (br * br + bi * bi) / 4;
        }
        out[2 * c] = fraction_of(px, n, half, first_high);
        if (paired)
            out[2 * c + 1] = fraction_of(py, n, half, first_high);
    }
}
