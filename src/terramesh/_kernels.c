/* terramesh's compiled kernels in C, called through ctypes (terramesh/compiled.py, which runs
 * them on threads over disjoint ranges: ctypes lets go of the GIL for each call): the
 * validation's census, node, face and quality passes, the .inp writer's digits and the FE far
 * field's Boussinesq sum.
 *
 * Why C and not numba (which they were until issue 16): numba's import, its LLVM and the load
 * of its cached kernels cost ~0.7 s and ~200 MB in every process, a first compilation after an
 * install 12-14 s; this library loads in a millisecond with no resident compiler. Each kernel's
 * statement is in the Python module that calls it (check/_census_kernel.py, _node_kernel.py,
 * _quality_kernel.py, export/_text.py, fem/reference.py); the arithmetic is the same there, in
 * the same order, without contraction into FMA (-ffp-contract=off), so the measures and the
 * digits do not depend on the machine.
 *
 * Built as the extension module terramesh._kernels (so that setuptools builds and installs it
 * where Python's own extensions go; the module is empty, ctypes opens the file). MIT, like the
 * rest of terramesh. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__x86_64__) || defined(__i386__)
#include <cpuid.h>
#endif

typedef int64_t i64;
typedef uint64_t u64;

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif
#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif
/* The quality loop in AVX-512, AVX2 and baseline versions, picked at load (GNU ifunc: x86-64 with
 * glibc and GCC only; elsewhere, e.g. aarch64 or musl, the baseline alone, still vectorised). */
#if defined(__x86_64__) && defined(__GLIBC__) && defined(__GNUC__) && !defined(__clang__)
#define VECTOR_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define VECTOR_CLONES
#endif
#define CHUNK ((i64)1 << 16) /* points or faces per chunk of the bounds and spreads */
#define BLOCK 2048           /* tets per block of tet_measures (12 coordinates each: 192 KB, in L2) */

static inline i64 imin(i64 a, i64 b) { return b < a ? b : a; }
static inline i64 imax(i64 a, i64 b) { return b > a ? b : a; }
/* Python's min and max (the first unless the second is smaller / larger): NaN as numba had it. */
static inline double dmin(double a, double b) { return b < a ? b : a; }
static inline double dmax(double a, double b) { return b > a ? b : a; }

/* The four ids ascending and the parity of the permutation (five comparators). */
static inline void sorted4(i64 a, i64 b, i64 c, i64 d, i64 *v, i64 *par) {
    i64 p = 0, t;
    if (a > b) { t = a; a = b; b = t; p ^= 1; }
    if (c > d) { t = c; c = d; d = t; p ^= 1; }
    if (a > c) { t = a; a = c; c = t; p ^= 1; }
    if (b > d) { t = b; b = d; d = t; p ^= 1; }
    if (b > c) { t = b; b = c; c = t; p ^= 1; }
    v[0] = a; v[1] = b; v[2] = c; v[3] = d;
    *par = p;
}

/* The three ids ascending, parity 1 for an odd permutation. */
static inline void sorted3(i64 a, i64 b, i64 c, i64 *s, i64 *par) {
    i64 p = 0, t;
    if (a > b) { t = a; a = b; b = t; p ^= 1; }
    if (b > c) { t = b; b = c; c = t; p ^= 1; }
    if (a > b) { t = a; a = b; b = t; p ^= 1; }
    s[0] = a; s[1] = b; s[2] = c;
    *par = p;
}

/* ---- census (_census_kernel.py): buckets by lowest id ---------------------------------- */

/* Sift a[i] down the max-heap a[:n]. */
static void sift(i64 *a, i64 i, i64 n) {
    for (;;) {
        i64 c = 2 * i + 1;
        if (c >= n) return;
        if (c + 1 < n && a[c + 1] > a[c]) c++;
        if (a[i] >= a[c]) return;
        i64 t = a[i]; a[i] = a[c]; a[c] = t;
        i = c;
    }
}

/* a[:k] sorted in place, a[:sorted] being so already: by insertion of the rest. */
static inline void insert_keys(i64 *a, i64 sorted, i64 k) {
    for (i64 i = sorted > 1 ? sorted : 1; i < k; i++) {
        i64 x = a[i], j = i;
        while (j > 0 && a[j - 1] > x) { a[j] = a[j - 1]; j--; }
        a[j] = x;
    }
}

/* a[:k] sorted in place: by insertion up to 48 keys (a lattice's buckets hold 14-34), else by
 * heapsort (a node in many tets, e.g. a fan's centre: no quadratic sort). */
static void sort_keys(i64 *a, i64 k) {
    if (k > 48) {
        for (i64 top = k / 2 - 1; top >= 0; top--) sift(a, top, k);
        for (i64 end = k - 1; end > 0; end--) {
            i64 t = a[0]; a[0] = a[end]; a[end] = t;
            sift(a, 0, end);
        }
        return;
    }
    insert_keys(a, 1, k);
}

/* The runs of the sorted bucket loc[:k], counted into r = (faces, boundary, interior,
 * non-manifold, misfit); each key in a run of one (a boundary face) stored as ~key. */
static void count_runs(i64 *loc, i64 k, i64 *r) {
    i64 i = 0;
    while (i < k) {
        i64 j = i + 1;
        while (j < k && (loc[j] ^ loc[i]) < 2) j++;
        r[0]++;
        if (j - i == 1) {
            r[1]++;
            loc[i] = ~loc[i];
        } else if (j - i == 2) {
            if (loc[i + 1] == loc[i]) r[4]++;
            else r[2]++;
        } else {
            r[3]++;
        }
        i = j;
    }
}

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define NETWORK_SORT 1
/* Buckets of up to 32 keys sorted by sorting networks in AVX-512 registers (eight keys each;
 * the lanes past the bucket hold INT64_MAX, which sorts last), 33-36 keys by the network on
 * the first 32 and insertion of the rest. The insertion sort had spent most of the census's
 * scan on its mispredicted ends: a lattice's buckets (14 and 34 keys) arrive ~6 inversions a
 * key out of order. Each layer of a network is a permutation, a min, a max and a blend. */
#define AVX512 __attribute__((target("avx512f")))
#define AVX512_INLINE __attribute__((target("avx512f"), always_inline))
static const i64 NET8[6][8] = {{2, 3, 0, 1, 6, 7, 4, 5}, {4, 5, 6, 7, 0, 1, 2, 3}, {1, 0, 3, 2, 5, 4, 7, 6},
                               {0, 1, 4, 5, 2, 3, 6, 7}, {0, 4, 2, 6, 1, 5, 3, 7}, {0, 2, 1, 4, 3, 6, 5, 7}};
static const __mmask8 NET8_MAX[6] = {0xcc, 0xf0, 0xaa, 0x30, 0x50, 0x54}; /* (the lanes taking the max) */
static const i64 REVERSE8[8] = {7, 6, 5, 4, 3, 2, 1, 0};

/* Compare-exchange lane i with lane perm[i]: the lanes in max_lanes keep the larger. */
AVX512_INLINE static inline __m512i exchange(__m512i v, __m512i perm, __mmask8 max_lanes) {
    __m512i w = _mm512_permutexvar_epi64(perm, v);
    return _mm512_mask_mov_epi64(_mm512_min_epi64(v, w), max_lanes, _mm512_max_epi64(v, w));
}

/* Eight keys ascending (19 comparators in six layers; checked on all 256 0-1 inputs). */
AVX512_INLINE static inline __m512i sort8(__m512i v) {
    for (int l = 0; l < 6; l++) v = exchange(v, _mm512_loadu_si512(NET8[l]), NET8_MAX[l]);
    return v;
}

/* A bitonic register ascending: half-cleaners at distances 4, 2, 1. */
AVX512_INLINE static inline __m512i clean8(__m512i v) {
    v = exchange(v, _mm512_loadu_si512(NET8[1]), 0xf0);
    v = exchange(v, _mm512_loadu_si512(NET8[0]), 0xcc);
    return exchange(v, _mm512_loadu_si512(NET8[2]), 0xaa);
}

/* Registers x[0..n) (n = 2 or 4), each half sorted, merged: the second half reversed and
 * folded onto the first (a bitonic sequence), then cleaned at halving distances. */
AVX512_INLINE static inline void merge(__m512i *x, int n) {
    const __m512i rev = _mm512_loadu_si512(REVERSE8);
    int h = n / 2;
    for (int i = 0; i < h; i++) {
        __m512i a = x[i], b = _mm512_permutexvar_epi64(rev, x[n - 1 - i]);
        x[i] = _mm512_min_epi64(a, b);
        x[n - 1 - i] = _mm512_max_epi64(a, b);
    }
    for (int d = h / 2; d >= 1; d /= 2) /* (distances of whole registers: 16 and 8 keys) */
        for (int i = 0; i < n; i++)
            if (!(i & d)) {
                __m512i a = x[i], b = x[i + d];
                x[i] = _mm512_min_epi64(a, b);
                x[i + d] = _mm512_max_epi64(a, b);
            }
    for (int i = 0; i < n; i++) x[i] = clean8(x[i]);
}

/* loc[:k] ascending, 1 <= k <= 36. */
AVX512 static void network_sort(i64 *loc, i64 k) {
    __m512i x[4];
    __mmask8 lanes[4]; /* (each register's keys) */
    int n = k <= 8 ? 1 : k <= 16 ? 2 : 4;
    i64 m = k < 32 ? k : 32;
    for (int u = 0; u < n; u++) {
        i64 left = m - 8 * u;
        lanes[u] = left >= 8 ? 0xff : left > 0 ? (__mmask8)((1u << left) - 1u) : 0;
        x[u] = sort8(_mm512_mask_loadu_epi64(_mm512_set1_epi64(INT64_MAX), lanes[u], loc + 8 * u));
    }
    if (n == 2) {
        merge(x, 2);
    } else if (n == 4) { /* (each case with its own constant n: the registers stay registers) */
        merge(x, 2);
        merge(x + 2, 2);
        merge(x, 4);
    }
    for (int u = 0; u < n; u++) _mm512_mask_storeu_epi64(loc + 8 * u, lanes[u], x[u]);
    insert_keys(loc, m, k); /* (33-36 keys: the rest by insertion) */
}
#endif

/* _census_kernel.scan_buckets, node ranges p0 .. p1 - 1 of bounds (each bucket sorted in place,
 * in L1: no buffer, no copy back); the networks where the CPU has AVX-512, unless network = 0. */
EXPORT void scan_buckets(i64 *out, const i64 *offs, i64 base, const i64 *bounds, i64 p0, i64 p1, i64 *counts, int network) {
#ifdef NETWORK_SORT
    const int wide = network && __builtin_cpu_supports("avx512f");
#else
    (void)network;
#endif
    for (i64 p = p0; p < p1; p++) {
        i64 r[5] = {0, 0, 0, 0, 0};
        for (i64 v = bounds[p]; v < bounds[p + 1]; v++) {
            i64 *loc = out + (offs[v] - base), k = offs[v + 1] - offs[v];
#ifdef NETWORK_SORT
            if (wide && k >= 2 && k <= 36) network_sort(loc, k);
            else
#endif
                sort_keys(loc, k);
            count_runs(loc, k, r);
        }
        for (int j = 0; j < 5; j++) counts[5 * p + j] = r[j];
    }
}

/* ---- nodes and faces (_node_kernel.py) -------------------------------------------------- */

/* _node_kernel.bounds, chunks c0 .. c1 - 1: (min x, y, z, max x, y, z) of each. */
EXPORT void point_bounds(const double *points, i64 n, i64 c0, i64 c1, double *out) {
    for (i64 c = c0; c < c1; c++) {
        double lo0 = INFINITY, lo1 = INFINITY, lo2 = INFINITY, hi0 = -INFINITY, hi1 = -INFINITY, hi2 = -INFINITY;
        i64 end = (c + 1) * CHUNK < n ? (c + 1) * CHUNK : n;
        for (i64 i = c * CHUNK; i < end; i++) {
            double x = points[3 * i], y = points[3 * i + 1], z = points[3 * i + 2];
            lo0 = dmin(lo0, x); lo1 = dmin(lo1, y); lo2 = dmin(lo2, z);
            hi0 = dmax(hi0, x); hi1 = dmax(hi1, y); hi2 = dmax(hi2, z);
        }
        double *o = out + 6 * c;
        o[0] = lo0; o[1] = lo1; o[2] = lo2; o[3] = hi0; o[4] = hi1; o[5] = hi2;
    }
}

/* One uint64 of three (splitmix64's finaliser folded in per column: the bit patterns of round
 * coordinates end in long runs of zeros, which a plain multiply-xor keeps). */
static inline u64 mix(u64 a, u64 b, u64 c) {
    u64 h = a * 0x9E3779B97F4A7C15ULL;
    h ^= h >> 31;
    h = (h ^ b) * 0xC2B2AE3D27D4EB4FULL;
    h ^= h >> 31;
    h = (h ^ c) * 0xBF58476D1CE4E5B9ULL;
    h ^= h >> 29;
    return h;
}

/* _node_kernel.quantised_hashes. */
EXPORT void quantised_hashes(const double *points, i64 n, const double *lo, double step, i64 *out) {
    for (i64 i = 0; i < n; i++) {
        i64 a = (i64)rint((points[3 * i] - lo[0]) / step);
        i64 b = (i64)rint((points[3 * i + 1] - lo[1]) / step);
        i64 c = (i64)rint((points[3 * i + 2] - lo[2]) / step);
        out[i] = (i64)mix((u64)a, (u64)b, (u64)c);
    }
}

/* _node_kernel.point_hashes: the hash of the bit patterns of row idx[i] of points (row i without
 * idx), -0.0 taken as 0.0 (equal coordinates, equal hashes). */
EXPORT void point_hashes(const double *points, const i64 *idx, i64 n, i64 *out) {
    for (i64 i = 0; i < n; i++) {
        const double *p = points + 3 * (idx ? idx[i] : i);
        u64 b[3];
        for (int j = 0; j < 3; j++) {
            double x = p[j] == 0.0 ? 0.0 : p[j];
            memcpy(b + j, &x, sizeof x);
        }
        out[i] = (i64)mix(b[0], b[1], b[2]);
    }
}

/* _node_kernel.run_firsts: rep[order[i]] = order[j], j the first of i's run of equal keys. */
EXPORT void run_firsts(const i64 *keys, const i64 *order, i64 n, i64 *rep) {
    i64 first = 0;
    for (i64 i = 0; i < n; i++) {
        if (i && keys[i] != keys[i - 1]) first = i;
        rep[order[i]] = order[first];
    }
}

/* _node_kernel.rows_differ: res[0] = the points whose coordinates differ from those of their
 * representative rep[i] (point i: row idx[i] of points for i < k, else row i - k of more). */
EXPORT void rows_differ(const double *points, const i64 *idx, i64 k, const double *more, i64 n, const i64 *rep, i64 *res) {
    i64 bad = 0;
    for (i64 i = 0; i < n; i++) {
        i64 r = rep[i];
        const double *a = i < k ? points + 3 * idx[i] : more + 3 * (i - k);
        const double *b = r < k ? points + 3 * idx[r] : more + 3 * (r - k);
        bad += !(a[0] == b[0] && a[1] == b[1] && a[2] == b[2]);
    }
    res[0] = bad;
}

/* _node_kernel.edge_runs: res = (distinct undirected edges, those not used once each way). */
EXPORT void edge_runs(const i64 *keys, i64 n, i64 *res) {
    i64 runs = 0, bad = 0, i = 0;
    while (i < n) {
        i64 j = i + 1;
        while (j < n && (keys[j] >> 1) == (keys[i] >> 1)) j++;
        runs++;
        if (!(j - i == 2 && (keys[i] & 1) == 0 && (keys[i + 1] & 1) == 1)) bad++;
        i = j;
    }
    res[0] = runs; res[1] = bad;
}

/* ---- sorting (compiled.sort, argsort) -------------------------------------------------- */

/* The CPU's family (AMD and Intel number them apart) if it is an AMD x86 CPU, else 0: family 19h
 * (25) with AVX-512 is Zen 4, where NumPy's AVX-512 sort is slow (compiled.numpy_sorts_slowly). */
EXPORT int amd_family(void) {
#if defined(__x86_64__) || defined(__i386__)
    unsigned a, b, c, d;
    if (!__get_cpuid(0, &a, &b, &c, &d)) return 0;
    if (b != 0x68747541u || d != 0x69746e65u || c != 0x444d4163u) return 0; /* "AuthenticAMD" */
    if (!__get_cpuid(1, &a, &b, &c, &d)) return 0;
    unsigned family = (a >> 8) & 0xf;
    return (int)(family == 0xf ? family + ((a >> 20) & 0xff) : family);
#else
    return 0;
#endif
}

/* keys[:n] ascending as int64 and, with perm, perm[:n] the stable order (perm[i] = where the i-th
 * smallest key was): an LSD radix sort of 8 bits a pass that skips the digits every key shares
 * (packed face and edge keys leave many high bits alike). Returns -1 if it cannot allocate. */
EXPORT int radix_sort(i64 *keys, i64 n, i64 *perm) {
    enum { BITS = 8, R = 1 << BITS, D = 64 / BITS };
    const u64 sign = (u64)1 << 63; /* (the sign bit flipped: int64 order as unsigned order) */
    if (perm)
        for (i64 i = 0; i < n; i++) perm[i] = i;
    if (n < 2) return 0;
    i64(*count)[R] = calloc(D, sizeof *count);
    u64 *buf = malloc((size_t)n * sizeof(u64));
    i64 *pbuf = perm ? malloc((size_t)n * sizeof(i64)) : NULL;
    if (!count || !buf || (perm && !pbuf)) {
        free(count); free(buf); free(pbuf);
        return -1;
    }
    u64 *src = (u64 *)keys, *dst = buf;
    i64 *psrc = perm, *pdst = pbuf;
    for (i64 i = 0; i < n; i++) {
        u64 x = src[i] ^ sign;
        for (int d = 0; d < D; d++) count[d][(x >> (BITS * d)) & (R - 1)]++;
    }
    for (int d = 0; d < D; d++) {
        i64 *c = count[d], at = 0;
        int shared = 0;
        for (int k = 0; k < R; k++) shared |= c[k] == n;
        if (shared) continue; /* (every key has this digit: the pass would move nothing) */
        for (int k = 0; k < R; k++) { i64 t = c[k]; c[k] = at; at += t; }
        for (i64 i = 0; i < n; i++) {
            u64 x = src[i];
            i64 o = c[((x ^ sign) >> (BITS * d)) & (R - 1)]++;
            dst[o] = x;
            if (perm) pdst[o] = psrc[i];
        }
        u64 *t = src; src = dst; dst = t;
        i64 *pt = psrc; psrc = pdst; pdst = pt;
    }
    if (src != (u64 *)keys) memcpy(keys, src, (size_t)n * sizeof(u64));
    if (perm && psrc != perm) memcpy(perm, psrc, (size_t)n * sizeof(i64));
    free(count); free(buf); free(pbuf);
    return 0;
}

/* ---- quality (_quality_kernel.py) ------------------------------------------------------- */

/* One block of k tets from their edge vectors in columns X (9, BLOCK): no calls and no branches
 * but selects, so the compiler vectorises it (AVX-512 or AVX2 where the CPU has it, chosen at load;
 * the same values from each: IEEE division and square root, no FMA). */
VECTOR_CLONES static void measure_block(const double *restrict X, i64 k, double *restrict vol,
                                                                            double *restrict min_dih, double *restrict max_dih,
                                                                            double *restrict rr, double *restrict ar) {
    const double two_root6 = 2.0 * sqrt(6.0);
    for (i64 i = 0; i < k; i++) {
        double x1 = X[i], y1 = X[BLOCK + i], z1 = X[2 * BLOCK + i];
        double x2 = X[3 * BLOCK + i], y2 = X[4 * BLOCK + i], z2 = X[5 * BLOCK + i];
        double x3 = X[6 * BLOCK + i], y3 = X[7 * BLOCK + i], z3 = X[8 * BLOCK + i];
        double x21 = x2 - x1, y21 = y2 - y1, z21 = z2 - z1;
        double x31 = x3 - x1, y31 = y3 - y1, z31 = z3 - z1;
        double x32 = x3 - x2, y32 = y3 - y2, z32 = z3 - z2;
        /* outward normals of the faces opposite each corner (twice their areas) */
        double n0x = y21 * z31 - z21 * y31, n0y = z21 * x31 - x21 * z31, n0z = x21 * y31 - y21 * x31;
        double n1x = y3 * z2 - z3 * y2, n1y = z3 * x2 - x3 * z2, n1z = x3 * y2 - y3 * x2;
        double n2x = y1 * z3 - z1 * y3, n2y = z1 * x3 - x1 * z3, n2z = x1 * y3 - y1 * x3;
        double n3x = y2 * z1 - z2 * y1, n3y = z2 * x1 - x2 * z1, n3z = x2 * y1 - y2 * x1;
        double l0 = sqrt(n0x * n0x + n0y * n0y + n0z * n0z), l1 = sqrt(n1x * n1x + n1y * n1y + n1z * n1z);
        double l2 = sqrt(n2x * n2x + n2y * n2y + n2z * n2z), l3 = sqrt(n3x * n3x + n3y * n3y + n3z * n3z);
        double i0 = 1.0 / l0, i1 = 1.0 / l1, i2 = 1.0 / l2, i3 = 1.0 / l3;
        double v6 = x1 * (y2 * z3 - z2 * y3) + y1 * (z2 * x3 - x2 * z3) + z1 * (x2 * y3 - y2 * x3);
        vol[i] = v6 / 6.0;
        double c01 = -(n0x * n1x + n0y * n1y + n0z * n1z) * i0 * i1;
        double c02 = -(n0x * n2x + n0y * n2y + n0z * n2z) * i0 * i2;
        double c03 = -(n0x * n3x + n0y * n3y + n0z * n3z) * i0 * i3;
        double c12 = -(n1x * n2x + n1y * n2y + n1z * n2z) * i1 * i2;
        double c13 = -(n1x * n3x + n1y * n3y + n1z * n3z) * i1 * i3;
        double c23 = -(n2x * n3x + n2y * n3y + n2z * n3z) * i2 * i3;
        min_dih[i] = dmin(1.0, dmax(-1.0, dmax(dmax(dmax(c01, c02), dmax(c03, c12)), dmax(c13, c23))));
        max_dih[i] = dmin(1.0, dmax(-1.0, dmin(dmin(dmin(c01, c02), dmin(c03, c12)), dmin(c13, c23))));
        double area = l0 + l1 + l2 + l3;
        double s0 = x1 * x1 + y1 * y1 + z1 * z1, s1 = x2 * x2 + y2 * y2 + z2 * z2, s2 = x3 * x3 + y3 * y3 + z3 * z3;
        double s3 = x21 * x21 + y21 * y21 + z21 * z21, s4 = x31 * x31 + y31 * y31 + z31 * z31, s5 = x32 * x32 + y32 * y32 + z32 * z32;
        /* Opposite edge pairs (ab, cd), (ac, bd), (ad, bc): R = sqrt(...) / (24 V). */
        double p = sqrt(s0 * s5), q = sqrt(s1 * s4), r = sqrt(s2 * s3);
        double circ = sqrt(dmax((p + q + r) * (p + q - r) * (p - q + r) * (-p + q + r), 0.0)) / (4.0 * v6);
        double inr = 0.5 * v6 / (0.5 * area); /* 3 V / S */
        int good = v6 > 0;
        double ratio = 3.0 * inr / circ;
        double aspect = sqrt(dmax(dmax(dmax(s0, s1), dmax(s2, s3)), dmax(s4, s5))) / (two_root6 * inr);
        rr[i] = good ? ratio : 0.0;
        ar[i] = good ? aspect : INFINITY;
    }
}

static inline double angle(const double *a, const double *b) {
    double cx = a[1] * b[2] - a[2] * b[1], cy = a[2] * b[0] - a[0] * b[2], cz = a[0] * b[1] - a[1] * b[0];
    return atan2(sqrt(cx * cx + cy * cy + cz * cz), -(a[0] * b[0] + a[1] * b[1] + a[2] * b[2]));
}

static inline void cross(double ax, double ay, double az, double bx, double by, double bz, double *c) {
    c[0] = ay * bz - az * by;
    c[1] = az * bx - ax * bz;
    c[2] = ax * by - ay * bx;
}

/* (min, max) dihedral angle in degrees of the tet of edges (1), (2), (3) from its first corner,
 * from atan2(|n_i x n_j|, -n_i . n_j) of the six face pairs: exact to round-off however thin. */
static void thin_angles(double x1, double y1, double z1, double x2, double y2, double z2, double x3, double y3, double z3, double *mn,
                        double *mx) {
    double n[4][3];
    cross(x2 - x1, y2 - y1, z2 - z1, x3 - x1, y3 - y1, z3 - z1, n[0]);
    cross(x3, y3, z3, x2, y2, z2, n[1]);
    cross(x1, y1, z1, x3, y3, z3, n[2]);
    cross(x2, y2, z2, x1, y1, z1, n[3]);
    double e[6] = {angle(n[0], n[1]), angle(n[0], n[2]), angle(n[0], n[3]), angle(n[1], n[2]), angle(n[1], n[3]), angle(n[2], n[3])};
    double lo = e[0], hi = e[0];
    for (int i = 1; i < 6; i++) {
        lo = dmin(lo, e[i]);
        hi = dmax(hi, e[i]);
    }
    *mn = lo * (180.0 / M_PI);
    *mx = hi * (180.0 / M_PI);
}

/* _quality_kernel.block_summary, chunks c0 .. c1 - 1 of chunk tets. */
EXPORT void block_summary(const double *mn, const double *mx, const double *rr, const double *ar, i64 n, double inv_d, double inv_r, i64 chunk,
                          i64 c0, i64 c1, i64 *hist_d, i64 nd, i64 *hist_r, i64 nr, double *red) {
    for (i64 c = c0; c < c1; c++) {
        double lo_mn = INFINITY, hi_mx = 0.0, lo_rr = INFINITY, hi_ar = 0.0, s_ar = 0.0;
        i64 end = (c + 1) * chunk < n ? (c + 1) * chunk : n;
        for (i64 t = c * chunk; t < end; t++) {
            /* the bin of the truncated value, clipped to [0, n - 1]; NaN (never made) to bin 0 */
            double d = mn[t] * inv_d, r = rr[t] * inv_r;
            hist_d[c * nd + (d >= 1.0 ? (d < (double)nd ? (i64)d : nd - 1) : 0)] += 1;
            hist_r[c * nr + (r >= 1.0 ? (r < (double)nr ? (i64)r : nr - 1) : 0)] += 1;
            lo_mn = dmin(lo_mn, mn[t]);
            hi_mx = dmax(hi_mx, mx[t]);
            lo_rr = dmin(lo_rr, rr[t]);
            hi_ar = dmax(hi_ar, ar[t]);
            if (isfinite(ar[t])) s_ar += ar[t];
        }
        double *o = red + 5 * c;
        o[0] = lo_mn; o[1] = hi_mx; o[2] = lo_rr; o[3] = hi_ar; o[4] = s_ar;
    }
}

/* ---- numbers as text (export/_text.py) ------------------------------------------------- */

/* Digits of v >= 0 (a comparison chain: no division). */
static inline int n_digits(i64 v) {
    if (v < 10000) return v < 10 ? 1 : v < 100 ? 2 : v < 1000 ? 3 : 4;
    if (v < 100000000) return v < 100000 ? 5 : v < 1000000 ? 6 : v < 10000000 ? 7 : 8;
    int n = 9;
    for (i64 t = v / 1000000000; t > 0; t /= 10) n++;
    return n;
}

/* v >= 0 as decimal digits at buf + pos, right to left two at a time from the 200-byte table
 * of pairs; returns the position after them. */
static inline i64 put_int(uint8_t *buf, i64 pos, i64 v, const uint8_t *pairs) {
    int n = n_digits(v);
    i64 p = pos + n;
    while (v >= 100) {
        i64 q = v / 100, r = 2 * (v - q * 100);
        p -= 2;
        buf[p] = pairs[r];
        buf[p + 1] = pairs[r + 1];
        v = q;
    }
    if (v >= 10) {
        buf[p - 2] = pairs[2 * v];
        buf[p - 1] = pairs[2 * v + 1];
    } else {
        buf[p - 1] = (uint8_t)(48 + v);
    }
    return pos + n;
}

/* Veltkamp's split of x into two 26-bit halves. */
static inline void split(double x, double *hi, double *lo) {
    double t = 134217729.0 * x; /* 2^27 + 1 */
    *hi = t - (t - x);
    *lo = x - *hi;
}

/* round(a 10^(16 - e)) from the exact product p + err (Dekker): p is an even integer-valued
 * double here (>= 2^53), so rint(err) rounds the exact value half-even. */
static inline i64 mantissa(double a, int e, const double *pow10) {
    double b = pow10[16 - e], p = a * b, ah, al, bh, bl;
    split(a, &ah, &al);
    split(b, &bh, &bl);
    double err = ((ah * bh - p) + ah * bl + al * bh) + al * bl;
    return (i64)p + (i64)rint(err);
}

/* The e in [-1, 16] with 10^e <= a < 10^(e+1), for a in [0.1, 1e17): a binary search of the
 * exact powers of ten (no log10, no off-by-one to correct). */
static inline int exponent(double a, const double *pow10) {
    int lo = 0, hi = 17;
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (pow10[mid] <= a) lo = mid + 1;
        else hi = mid;
    }
    return lo - 1;
}

/* _text.node_lines' rows lo .. hi - 1: "id, x, y, z\n", the floats exactly as %.17g prints
 * them (zero, or magnitudes in [0.1, 1e17): the caller's to ensure); returns the end. */
static i64 node_rows(i64 first, const double *points, i64 lo, i64 hi, uint8_t *buf, i64 pos, const uint8_t *pairs, const double *pow10) {
    uint8_t digits[17];
    for (i64 i = lo; i < hi; i++) {
        pos = put_int(buf, pos, first + i, pairs);
        for (int j = 0; j < 3; j++) {
            buf[pos] = 44; /* ", " */
            buf[pos + 1] = 32;
            pos += 2;
            double x = points[3 * i + j];
            if (x < 0 || (x == 0 && signbit(x))) buf[pos++] = 45; /* "-" */
            double a = fabs(x);
            if (a == 0) {
                buf[pos++] = 48;
                continue;
            }
            int e = exponent(a, pow10);
            i64 m = mantissa(a, e, pow10); /* (>= 10^16: a >= 10^e exactly) */
            if (m >= 100000000000000000LL && e < 16) { /* (rounded up to the next power of ten) */
                e++;
                m = mantissa(a, e, pow10);
            }
            for (int k = 17; k > 1; k -= 2) { /* (the 17 digits as ASCII, right to left, two a step) */
                i64 q = m / 100, r = 2 * (m - q * 100);
                digits[k - 2] = pairs[r];
                digits[k - 1] = pairs[r + 1];
                m = q;
            }
            digits[0] = (uint8_t)(48 + m);
            int last = 16;
            while (last > 0 && digits[last] == 48) last--; /* (trailing zeros dropped, as %g does) */
            if (e < 0) { /* 0.ddd */
                buf[pos] = 48;
                buf[pos + 1] = 46;
                pos += 2;
                for (int k = 0; k <= last; k++) buf[pos++] = digits[k];
                continue;
            }
            for (int k = 0; k <= e; k++) buf[pos++] = digits[k];
            if (last > e) {
                buf[pos++] = 46; /* "." */
                for (int k = e + 1; k <= last; k++) buf[pos++] = digits[k];
            }
        }
        buf[pos++] = 10;
    }
    return pos;
}

/* _text.node_lines: blocks b0 .. b1 - 1 of `block` rows, block b written from b block width,
 * its length into lengths[b]. */
EXPORT void node_blocks(i64 first, const double *points, i64 n, i64 block, i64 width, uint8_t *buf, const uint8_t *pairs, const double *pow10,
                        i64 b0, i64 b1, i64 *lengths) {
    for (i64 b = b0; b < b1; b++) {
        i64 lo = b * block, hi = lo + block < n ? lo + block : n, start = lo * width;
        lengths[b] = node_rows(first, points, lo, hi, buf, start, pairs, pow10) - start;
    }
}

/* ---- the far field (fem/reference.py) --------------------------------------------------- */

/* reference._boussinesq_kernel: points i0 .. i1 - 1 (k, 3), each summing the loads of every
 * source cell j at the middle of the rock it stands for, into out (k, 6) as xx yy zz xy yz xz. */
EXPORT void boussinesq(const double *x, const double *zs, const double *nu, i64 n_src, const double *sx, const double *sy, const double *srz,
                       const double *srho, const double *zc, const double *area, double g, i64 i0, i64 i1, double *out) {
    for (i64 i = i0; i < i1; i++) {
        double k = 1.0 - 2.0 * nu[i], a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0, a4 = 0.0, a5 = 0.0;
        for (i64 j = 0; j < n_src; j++) {
            double P = g * (srz[j] - srho[j] * zs[i]) * area[j];
            double d = dmax(0.5 * (zc[j] + zs[i]) - x[3 * i + 2], 1e-6);
            double dx = x[3 * i] - sx[j], dy = x[3 * i + 1] - sy[j];
            double r2 = dx * dx + dy * dy, R2 = r2 + d * d, R = sqrt(R2), R5 = R2 * R2 * R;
            double c = P / (2.0 * M_PI);
            double s_r = c * (k / (R * (R + d)) - 3.0 * r2 * d / R5);
            double s_t = c * k * (d / (R2 * R) - 1.0 / (R * (R + d)));
            double Ai = r2 > 0.0 ? (s_r - s_t) / r2 : 0.0;
            double q = 3.0 * c * d * d / R5;
            a0 += s_t + Ai * dx * dx;
            a1 += s_t + Ai * dy * dy;
            a2 += -q * d;
            a3 += Ai * dx * dy;
            a4 += q * dy;
            a5 += q * dx;
        }
        double *o = out + 6 * i;
        o[0] += a0; o[1] += a1; o[2] += a2; o[3] += a3; o[4] += a4; o[5] += a5;
    }
}

/* ---- the kernels that read or write ids, for int32 and int64 ids ------------------------- */

#define IDX int32_t
#define SUF i32
#include "_kernels_idx.h"
#undef IDX
#undef SUF

#define IDX int64_t
#define SUF i64
#include "_kernels_idx.h"
#undef IDX
#undef SUF

/* ---- the (empty) module ------------------------------------------------------------------ */

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernels", "terramesh's compiled kernels (used via ctypes)", -1, NULL, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
