/* The interval evaluator's arithmetic in C: the same kernels as rfl_codegen/certify/interval/ops.py, bit for bit.
 *
 * Each operation is computed in the default rounding (to nearest) and its ends moved one ulp outward
 * (nextafter toward -inf / +inf), as ops.down / ops.up do: after a correctly rounded +, -, *, / or sqrt the
 * exact result lies within half an ulp, so the moved ends enclose it.  The min and max of products follow
 * numpy's fmin / fmax (a NaN operand is skipped, both NaN give NaN), np.maximum propagates NaN, and NaN
 * "poisons" exactly where ops.py poisons.  tests/test_interval_c.py checks the results equal the numpy
 * kernels' on random and special operands (0, +-inf, NaN, subnormals, the largest doubles).
 *
 * Compiled by rfl_codegen/certify/interval/cbackend.py without -ffast-math and with -ffp-contract=off (a fused
 * multiply-add would change the rounded values the outward steps start from).
 */
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#if !defined(FLT_EVAL_METHOD) || FLT_EVAL_METHOD != 0
#error "the interval kernels need double arithmetic evaluated in double (FLT_EVAL_METHOD == 0)"
#endif

enum {
    OP_INPUT = 0, OP_OUTPUT = 1, OP_CONST = 2, OP_ADD = 3, OP_SUB = 4, OP_MUL = 5, OP_DIV = 6, OP_NEG = 7,
    OP_SQ = 8, OP_TWICE = 9, OP_MULC = 10, OP_ADDC = 11, OP_SUBC = 12, OP_RSUBC = 13, OP_DIVC = 14,
    OP_INV = 15, OP_ASSIGN = 16, OP_SQRT = 17
};

static inline uint64_t bits_of(double x) { uint64_t u; memcpy(&u, &x, sizeof u); return u; }
static inline double of_bits(uint64_t u) { double x; memcpy(&x, &u, sizeof x); return x; }

/* nextafter(x, -inf) and nextafter(x, +inf), as C99 (and numpy) define them, inlined */
static inline double down(double x) {
    if (x != x || x == -INFINITY) return x;
    if (x == 0.0) return -of_bits(1); /* the smallest subnormal */
    uint64_t u = bits_of(x);
    return of_bits(x > 0.0 ? u - 1 : u + 1);
}

static inline double up(double x) {
    if (x != x || x == INFINITY) return x;
    if (x == 0.0) return of_bits(1);
    uint64_t u = bits_of(x);
    return of_bits(x > 0.0 ? u + 1 : u - 1);
}

/* numpy's maximum: NaN if either is NaN */
static inline double np_maximum(double a, double b) {
    if (a != a) return a;
    if (b != b) return b;
    return a > b ? a : (b > a ? b : a);
}

static inline double min4(double a, double b, double c, double d) { return fmin(fmin(a, b), fmin(c, d)); }
static inline double max4(double a, double b, double c, double d) { return fmax(fmax(a, b), fmax(c, d)); }

static void kern_div(double al, double ah, double bl, double bh, double *lo, double *hi) {
    double q1 = al / bl, q2 = al / bh, q3 = ah / bl, q4 = ah / bh;
    double l = down(min4(q1, q2, q3, q4)), h = up(max4(q1, q2, q3, q4));
    if ((bl <= 0.0 && bh >= 0.0) || al != al || bl != bl) { l = NAN; h = NAN; }
    *lo = l;
    *hi = h;
}

/* Run instructions [0, n_instr) on N boxes.  L, H: the work registers, (n_work, N) row-major; in_lo, in_hi:
 * (n_in, N); out_lo, out_hi: (n_out, N).  Instruction k: op[k], its output register (or output row) o[k], operand
 * registers (or input row) a[k], b[k], constant c[k]. */
void rfl_interval_run(int n_instr, const int32_t *op, const int32_t *o, const int32_t *a, const int32_t *b,
                      const double *c, double *L, double *H, long N, const double *in_lo, const double *in_hi,
                      double *out_lo, double *out_hi) {
    for (int k = 0; k < n_instr; ++k) {
        double *Lo = L + (long)o[k] * N, *Ho = H + (long)o[k] * N;
        const double *La = L + (long)a[k] * N, *Ha = H + (long)a[k] * N;
        const double *Lb = L + (long)b[k] * N, *Hb = H + (long)b[k] * N;
        const double ck = c[k];
        long j;
        switch (op[k]) {
        case OP_INPUT:
            memcpy(Lo, in_lo + (long)a[k] * N, sizeof(double) * N);
            memcpy(Ho, in_hi + (long)a[k] * N, sizeof(double) * N);
            break;
        case OP_OUTPUT:
            memcpy(out_lo + (long)o[k] * N, La, sizeof(double) * N);
            memcpy(out_hi + (long)o[k] * N, Ha, sizeof(double) * N);
            break;
        case OP_CONST:
            for (j = 0; j < N; ++j) { Lo[j] = ck; Ho[j] = ck; }
            break;
        case OP_ADD:
            for (j = 0; j < N; ++j) {
                double l = down(La[j] + Lb[j]), h = up(Ha[j] + Hb[j]);
                Lo[j] = l; Ho[j] = h;
            }
            break;
        case OP_SUB:
            for (j = 0; j < N; ++j) {
                double l = down(La[j] - Hb[j]), h = up(Ha[j] - Lb[j]);
                Lo[j] = l; Ho[j] = h;
            }
            break;
        case OP_MUL:
            for (j = 0; j < N; ++j) {
                double al = La[j], ah = Ha[j], bl = Lb[j], bh = Hb[j];
                double p1 = al * bl, p2 = al * bh, p3 = ah * bl, p4 = ah * bh;
                Lo[j] = down(min4(p1, p2, p3, p4));
                Ho[j] = up(max4(p1, p2, p3, p4));
            }
            break;
        case OP_DIV:
            for (j = 0; j < N; ++j) {
                double l, h;
                kern_div(La[j], Ha[j], Lb[j], Hb[j], &l, &h);
                Lo[j] = l; Ho[j] = h;
            }
            break;
        case OP_INV:
            for (j = 0; j < N; ++j) {
                double l, h;
                kern_div(1.0, 1.0, La[j], Ha[j], &l, &h);
                Lo[j] = l; Ho[j] = h;
            }
            break;
        case OP_NEG:
            for (j = 0; j < N; ++j) {
                double l = -Ha[j], h = -La[j];
                Lo[j] = l; Ho[j] = h;
            }
            break;
        case OP_ASSIGN:
            if (Lo != La) {
                memmove(Lo, La, sizeof(double) * N);
                memmove(Ho, Ha, sizeof(double) * N);
            }
            break;
        case OP_TWICE:
            for (j = 0; j < N; ++j) {
                double l = down(2.0 * La[j]), h = up(2.0 * Ha[j]);
                Lo[j] = l; Ho[j] = h;
            }
            break;
        case OP_SQ:
            for (j = 0; j < N; ++j) {
                double al = La[j], ah = Ha[j];
                double l2 = al * al, h2 = ah * ah;
                double lo = al >= 0.0 ? l2 : (ah <= 0.0 ? h2 : 0.0);
                double l = np_maximum(down(lo), 0.0), h = up(np_maximum(l2, h2));
                if (al != al || ah != ah) { l = NAN; h = NAN; }
                Lo[j] = l; Ho[j] = h;
            }
            break;
        case OP_SQRT:
            for (j = 0; j < N; ++j) {
                double al = La[j], ah = Ha[j];
                double l = np_maximum(down(sqrt(np_maximum(al, 0.0))), 0.0), h = up(sqrt(np_maximum(ah, 0.0)));
                if (al < 0.0 || al != al || ah != ah) { l = NAN; h = NAN; }
                Lo[j] = l; Ho[j] = h;
            }
            break;
        case OP_MULC:
            if (ck == 0.0) {
                for (j = 0; j < N; ++j) {
                    double v = (La[j] != La[j] || Ha[j] != Ha[j]) ? NAN : 0.0;
                    Lo[j] = v; Ho[j] = v;
                }
            } else if (ck > 0.0) {
                for (j = 0; j < N; ++j) {
                    double l = down(La[j] * ck), h = up(Ha[j] * ck);
                    Lo[j] = l; Ho[j] = h;
                }
            } else {
                for (j = 0; j < N; ++j) {
                    double l = down(Ha[j] * ck), h = up(La[j] * ck);
                    Lo[j] = l; Ho[j] = h;
                }
            }
            break;
        case OP_ADDC:
            for (j = 0; j < N; ++j) {
                double l = down(La[j] + ck), h = up(Ha[j] + ck);
                Lo[j] = l; Ho[j] = h;
            }
            break;
        case OP_SUBC: /* a - c */
            for (j = 0; j < N; ++j) {
                double l = down(La[j] - ck), h = up(Ha[j] - ck);
                Lo[j] = l; Ho[j] = h;
            }
            break;
        case OP_RSUBC: /* c - a */
            for (j = 0; j < N; ++j) {
                double l = down(ck - Ha[j]), h = up(ck - La[j]);
                Lo[j] = l; Ho[j] = h;
            }
            break;
        case OP_DIVC: /* a / c, c != 0 */
            if (ck > 0.0) {
                for (j = 0; j < N; ++j) {
                    double l = down(La[j] / ck), h = up(Ha[j] / ck);
                    Lo[j] = l; Ho[j] = h;
                }
            } else {
                for (j = 0; j < N; ++j) {
                    double l = down(Ha[j] / ck), h = up(La[j] / ck);
                    Lo[j] = l; Ho[j] = h;
                }
            }
            break;
        default:
            break;
        }
    }
}
