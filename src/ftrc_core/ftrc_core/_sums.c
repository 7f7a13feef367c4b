/* The compiled path of ftrc_core.kernels: rules (a)-(c) of ftrc_core.protocol, per agent, literally.
 *
 * For every column i of a (width, m) gather table: gather agent i's received
 * values, form the differences with its own value, drop non-finite received
 * values and clamp overflowed differences (rule (a)), zero every difference of
 * an agent whose own value is not finite (rule (c)), sort the column with the
 * comparator network the caller passes (a sorting network: Python checks it on
 * every 0-1 input), trim the top and bottom `cut` rows as the reference path
 * does (a top row is replaced by min(row, 0), a bottom row by max(row, 0)) and
 * add the rows sequentially in ascending order (rule (b)).  The operations are
 * those of ftrc_core.kernels.reference_sums on the same values, so the sum is
 * the same float up to the sign of a zero result (the sorting network and
 * numpy.sort may order +0.0 and -0.0 differently), which rule (e) removes;
 * ftrc_core.kernels' docstring gives the argument.
 *
 * Build flags matter for that argument: no -ffast-math (it reassociates the
 * sum and assumes no NaN) and -ffp-contract=off (no fused multiply-add; there
 * is none to fuse here, the flag keeps it so).  Columns are processed LANES at
 * a time with the rows of the block side by side, so that each comparator is
 * a vector min and max over the lanes.  No Python.h: the library is loaded
 * with ctypes, which releases the GIL during the call, so threads over
 * disjoint columns run in parallel.
 */

#include <float.h>
#include <math.h>
#include <stdint.h>

#define LANES 16
#define MAX_ROWS 24

/* Raised when the calling convention below changes; ftrc_core.kernels checks it. */
int64_t ftrc_sums_abi(void) { return 1; }

#ifndef FTRC_SUMS_DIGEST
#define FTRC_SUMS_DIGEST ""
#endif

/* The SHA-256 of this file when it was built (setup.py), so that a stale library is not used. */
const char *ftrc_sums_digest(void) { return FTRC_SUMS_DIGEST; }

/* Largest width ftrc_gathered_sums accepts. */
int64_t ftrc_sums_max_rows(void) { return MAX_ROWS; }

/* The rows of one block, rules (a) and (c): returns the number of dropped values in cnt. */
static void gather_careful(double v[MAX_ROWS][LANES], const double *values, const int32_t *table,
                           int64_t stride, const double *own, int64_t width, int64_t lanes,
                           int64_t cnt[LANES]) {
    for (int64_t b = 0; b < LANES; b++) cnt[b] = 0;
    for (int64_t j = 0; j < width; j++) {
        const int32_t *row = table + j * stride;
        for (int64_t b = 0; b < lanes; b++) {
            double r = values[row[b]];
            int bad_received = !(fabs(r) <= DBL_MAX);
            int bad_own = !(fabs(own[b]) <= DBL_MAX);
            double d = r - own[b];
            if (!(fabs(d) <= DBL_MAX)) d = copysign(DBL_MAX, d);
            v[j][b] = (bad_received || bad_own) ? 0.0 : d;
            cnt[b] += bad_received;
        }
        for (int64_t b = lanes; b < LANES; b++) v[j][b] = 0.0;
    }
}

/* The rows of one block when every difference is finite (then every value is): 0 if not so. */
static int gather_fast(double v[MAX_ROWS][LANES], const double *values, const int32_t *table,
                       int64_t stride, const double *own, int64_t width) {
    int ok = 1;
    for (int64_t j = 0; j < width; j++) {
        const int32_t *row = table + j * stride;
        for (int64_t b = 0; b < LANES; b++) {
            double d = values[row[b]] - own[b];
            v[j][b] = d;
            ok &= fabs(d) <= DBL_MAX;
        }
    }
    return ok;
}

#if defined(__x86_64__) || defined(_M_X64)
#include <immintrin.h>

/* The comparators as vector min and max: minpd(x, y) is `x < y ? x : y`, maxpd(y, x) is
 * `y > x ? y : x`, exactly the scalar forms of the other branch (no NaN reaches here: rule (a)
 * ran first). */
__attribute__((target("avx"))) static void sort_rows_avx(double v[MAX_ROWS][LANES], const int32_t *network,
                                                         int64_t comparators) {
    for (int64_t c = 0; c < comparators; c++) {
        double *lo = v[network[2 * c]], *hi = v[network[2 * c + 1]];
        for (int64_t b = 0; b < LANES; b += 4) {
            __m256d x = _mm256_loadu_pd(lo + b), y = _mm256_loadu_pd(hi + b);
            _mm256_storeu_pd(lo + b, _mm256_min_pd(x, y));
            _mm256_storeu_pd(hi + b, _mm256_max_pd(y, x));
        }
    }
}

static void sort_rows_sse2(double v[MAX_ROWS][LANES], const int32_t *network, int64_t comparators) {
    for (int64_t c = 0; c < comparators; c++) {
        double *lo = v[network[2 * c]], *hi = v[network[2 * c + 1]];
        for (int64_t b = 0; b < LANES; b += 2) {
            __m128d x = _mm_loadu_pd(lo + b), y = _mm_loadu_pd(hi + b);
            _mm_storeu_pd(lo + b, _mm_min_pd(x, y));
            _mm_storeu_pd(hi + b, _mm_max_pd(y, x));
        }
    }
}

static void sort_rows(double v[MAX_ROWS][LANES], const int32_t *network, int64_t comparators, int avx) {
    if (avx) {
        sort_rows_avx(v, network, comparators);
    } else {
        sort_rows_sse2(v, network, comparators);
    }
}

static int has_avx(void) { return __builtin_cpu_supports("avx"); }
#else
static void sort_rows(double v[MAX_ROWS][LANES], const int32_t *network, int64_t comparators, int avx) {
    (void)avx;
    for (int64_t c = 0; c < comparators; c++) {
        double *lo = v[network[2 * c]], *hi = v[network[2 * c + 1]];
        for (int64_t b = 0; b < LANES; b++) {
            double x = lo[b], y = hi[b];
            lo[b] = x < y ? x : y;
            hi[b] = x < y ? y : x;
        }
    }
}

static int has_avx(void) { return 0; }
#endif

static void trimmed_sums(double v[MAX_ROWS][LANES], int64_t width, int64_t cut, double s[LANES]) {
    for (int64_t b = 0; b < LANES; b++) s[b] = 0.0;
    for (int64_t j = 0; j < width; j++) {
        int top = j >= width - cut, bottom = j < cut, first = j == 0;
        for (int64_t b = 0; b < LANES; b++) {
            double t = v[j][b];
            if (top) t = t < 0.0 ? t : 0.0;
            if (bottom) t = t > 0.0 ? t : 0.0;
            s[b] = first ? t : s[b] + t;
        }
    }
}

/* Rules (f) and (e) and eq. (3) on a sum, the operations of protocol._inputs_from_sums: mode 0 the sum
 * itself, 1 FTRC (alpha times numpy.sign of the sum), 2 the sum as the input (ARC-P, linear). */
static double input_of(double s, int64_t mode, double alpha, double deadband) {
    if (mode == 0) return s;
    if (deadband > 0.0 && fabs(s) < deadband) s = 0.0;
    if (mode == 1) s = (s > 0.0 ? 1.0 : (s < 0.0 ? -1.0 : s)) * alpha;
    return s + 0.0;
}

/* out[i] = agent i's input (or, mode 0, the ascending sum of its kept differences); dropped[i] += the
 * number of its received values dropped as non-finite.
 *
 * values: the input vector; table: (width, m) int32 indices into it (half the memory traffic of
 * int64: the table is most of what a step reads), row j at table + j * stride, every index checked
 * by the caller; own: (m,); network: `comparators` pairs (i, j), i < j, that sort
 * `width` rows; cut: rows trimmed per side (0 <= cut <= width); mode, alpha, deadband: input_of;
 * dropped may be NULL.  Returns 0, or -1 for arguments outside those ranges (nothing written).
 */
int ftrc_gathered_sums(const double *values, const int32_t *table, int64_t stride, const double *own,
                       int64_t width, int64_t m, int64_t cut, int64_t mode, double alpha, double deadband,
                       const int32_t *network, int64_t comparators, double *out, int64_t *dropped) {
    if (width < 0 || width > MAX_ROWS || cut < 0 || cut > width || mode < 0 || mode > 2) return -1;
    for (int64_t c = 0; c < 2 * comparators; c++) {
        if (network[c] < 0 || network[c] >= width) return -1;
    }
    double v[MAX_ROWS][LANES];
    double s[LANES];
    int64_t cnt[LANES];
    int avx = has_avx();
    for (int64_t base = 0; base < m; base += LANES) {
        int64_t lanes = m - base < LANES ? m - base : LANES;
        const int32_t *block = table + base;
        int fast = lanes == LANES && gather_fast(v, values, block, stride, own + base, width);
        if (fast) {
            for (int64_t b = 0; b < LANES; b++) cnt[b] = 0;
        } else {
            gather_careful(v, values, block, stride, own + base, width, lanes, cnt);
        }
        sort_rows(v, network, comparators, avx);
        trimmed_sums(v, width, cut, s);
        for (int64_t b = 0; b < lanes; b++) out[base + b] = input_of(s[b], mode, alpha, deadband);
        if (dropped && !fast) {  /* a fast block dropped nothing: spare the counters' memory traffic */
            for (int64_t b = 0; b < lanes; b++) dropped[base + b] += cnt[b];
        }
    }
    return 0;
}

/* The bank's Euler step and wire values, the operations of bank.euler_step and PolynomialG.__call__:
 * x[i] = x[i] + u[i] * factor (factor = dt steps, one product and one sum as numpy does them), then
 * wire[i] = Horner's rule on the new x[i] from the leading coefficient, r = r * x + c term by term
 * (`lead_first`, `terms` coefficients, leading first), or wire[i] = x[i] when terms is 0. */
void ftrc_integrate(double *x, const double *u, int64_t m, double factor, const double *lead_first,
                    int64_t terms, double *wire) {
    for (int64_t i = 0; i < m; i++) {
        double xi = x[i] + u[i] * factor;
        x[i] = xi;
        double r = terms ? lead_first[0] : xi;
        for (int64_t t = 1; t < terms; t++) r = r * xi + lead_first[t];
        wire[i] = r;
    }
}
