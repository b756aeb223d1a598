/* The kernels that read node ids, for one id type: included by _kernels.c once per type with
 * IDX (the C type) and SUF (the name suffix) defined. Each function's Python statement is in
 * the module named in its comment; the arithmetic is the same, in the same order. */

#define CAT_(a, b) a##_##b
#define CAT(a, b) CAT_(a, b)
#define F(name) CAT(name, SUF)

static inline void F(tet)(const IDX *tets, i64 t, i64 *v, i64 *par) {
    sorted4((i64)tets[4 * t], (i64)tets[4 * t + 1], (i64)tets[4 * t + 2], (i64)tets[4 * t + 3], v, par);
}

/* _census_kernel.tet_scan, chunks c0 .. c1 - 1. */
EXPORT void F(tet_scan)(const IDX *tets, i64 n, i64 chunk, i64 c0, i64 c1, i64 *clo, i64 *chi, i64 *info) {
    for (i64 c = c0; c < c1; c++) {
        i64 lo = (i64)1 << 62, hi = -1, dg = 0, spread = 0, vmax = -1, v[4], par;
        i64 end = (c + 1) * chunk < n ? (c + 1) * chunk : n;
        for (i64 t = c * chunk; t < end; t++) {
            F(tet)(tets, t, v, &par);
            if (v[0] == v[1] || v[1] == v[2] || v[2] == v[3]) dg++;
            lo = imin(lo, v[0]);
            hi = imax(hi, v[1]);
            spread = imax(spread, v[3] - v[0]);
            vmax = imax(vmax, v[3]);
        }
        clo[c] = lo;
        chi[c] = hi;
        info[3 * c] = dg;
        info[3 * c + 1] = spread;
        info[3 * c + 2] = vmax;
    }
}

/* _census_kernel.count_faces and fill_faces, node ranges p0 .. p1 - 1 of bounds. Without out:
 * cnt[v] += the faces of lowest id v. With out: each face of lowest id v placed at
 * out[cur[v - a0]], the cursor advancing. (uint32 counts and int32 cursors: as int64 ones, the
 * read-modify-writes of the same few counters tet after tet cost Zen 5 4x the time, the count
 * 0.31 against 0.065 s and the fill 0.66 against 0.47 s of one core at 31.5 M tets.) */
EXPORT void F(bucket_faces)(const IDX *tets, i64 n, i64 chunk, i64 n_chunks, const i64 *clo, const i64 *chi, const i64 *bounds, i64 p0,
                            i64 p1, uint32_t *cnt, i64 a0, int32_t *cur, i64 *out) {
    for (i64 p = p0; p < p1; p++) {
        i64 a = bounds[p], b = bounds[p + 1];
        for (i64 c = 0; c < n_chunks; c++) {
            if (clo[c] >= b || chi[c] < a) continue;
            i64 end = (c + 1) * chunk < n ? (c + 1) * chunk : n;
            for (i64 t = c * chunk; t < end; t++) {
                i64 v[4], par;
                F(tet)(tets, t, v, &par);
                if (!out) {
                    if (a <= v[0] && v[0] < b) cnt[v[0]] += 3; /* (three faces hold v0) */
                    if (a <= v[1] && v[1] < b) cnt[v[1]] += 1; /* (the face without v0) */
                    continue;
                }
                i64 q = 1 - par;
                if (a <= v[1] && v[1] < b) {
                    i64 k = cur[v[1] - a0];
                    out[k] = ((v[2] - v[1]) << 32) | ((v[3] - v[1]) << 1) | par;
                    cur[v[1] - a0] = (int32_t)(k + 1);
                }
                if (a <= v[0] && v[0] < b) {
                    i64 k = cur[v[0] - a0];
                    /* (ascending: the bucket's insertion sort then moves fewer keys) */
                    out[k] = ((v[1] - v[0]) << 32) | ((v[2] - v[0]) << 1) | q;
                    out[k + 1] = ((v[1] - v[0]) << 32) | ((v[3] - v[0]) << 1) | par;
                    out[k + 2] = ((v[2] - v[0]) << 32) | ((v[3] - v[0]) << 1) | q;
                    cur[v[0] - a0] = (int32_t)(k + 3);
                }
            }
        }
    }
}

/* _census_kernel.boundary_rows, node ranges p0 .. p1 - 1 of bounds, into rows of IDX. */
EXPORT void F(boundary_rows)(const i64 *out, const i64 *offs, i64 base, const i64 *bounds, i64 p0, i64 p1, const i64 *at, IDX *rows) {
    const i64 mask = ((i64)1 << 32) - 1;
    for (i64 p = p0; p < p1; p++) {
        i64 r = at[p];
        for (i64 v = bounds[p]; v < bounds[p + 1]; v++) {
            for (i64 i = offs[v] - base; i < offs[v + 1] - base; i++) {
                if (out[i] < 0) {
                    i64 k = ~out[i];
                    rows[4 * r] = (IDX)v;
                    rows[4 * r + 1] = (IDX)(v + (k >> 32));
                    rows[4 * r + 2] = (IDX)(v + ((k & mask) >> 1));
                    rows[4 * r + 3] = (IDX)(k & 1);
                    r++;
                }
            }
        }
    }
}

/* _node_kernel.unpack_rows, into rows of IDX. */
EXPORT void F(unpack_rows)(const i64 *keys, i64 n, i64 w, IDX *rows) {
    for (i64 i = 0; i < n; i++) {
        i64 k = keys[i], t = k >> 1;
        i64 d2 = t % w;
        t /= w;
        i64 d1 = t % w, s0 = t / w;
        rows[4 * i] = (IDX)s0;
        rows[4 * i + 1] = (IDX)(s0 + d1);
        rows[4 * i + 2] = (IDX)(s0 + d2);
        rows[4 * i + 3] = (IDX)(k & 1);
    }
}

/* _census_kernel.query_counts, query faces i0 .. i1 - 1. */
EXPORT void F(query_counts)(const i64 *out, const i64 *offs, i64 base, i64 lo, i64 hi, const IDX *q, i64 i0, i64 i1, i64 *res) {
    const i64 limit = (i64)1 << 31;
    for (i64 i = i0; i < i1; i++) {
        i64 s[3], par;
        sorted3((i64)q[3 * i], (i64)q[3 * i + 1], (i64)q[3 * i + 2], s, &par);
        if (s[0] < lo || s[0] >= hi) continue;
        if (s[2] - s[0] >= limit) {
            res[i] = 0;
            continue;
        }
        i64 key = (((s[1] - s[0]) << 32) | ((s[2] - s[0]) << 1)) >> 1, c = 0;
        for (i64 j = offs[s[0]] - base; j < offs[s[0] + 1] - base; j++) {
            i64 k = out[j] < 0 ? ~out[j] : out[j];
            if ((k >> 1) == key) c++;
        }
        res[i] = c;
    }
}

/* _node_kernel.face_spread: per chunk of CHUNK faces (smallest id, largest id, largest s2 - s0). */
EXPORT void F(face_spread)(const IDX *faces, i64 n, i64 *out) {
    for (i64 c = 0; c * CHUNK < n; c++) {
        i64 lo = (i64)1 << 62, hi = -((i64)1 << 62), w = 0;
        i64 end = (c + 1) * CHUNK < n ? (c + 1) * CHUNK : n;
        for (i64 i = c * CHUNK; i < end; i++) {
            i64 s[3], par;
            sorted3((i64)faces[3 * i], (i64)faces[3 * i + 1], (i64)faces[3 * i + 2], s, &par);
            lo = imin(lo, s[0]);
            hi = imax(hi, s[2]);
            w = imax(w, s[2] - s[0]);
        }
        out[3 * c] = lo;
        out[3 * c + 1] = hi;
        out[3 * c + 2] = w;
    }
}

/* _node_kernel.face_keys: ((s0 W + s1 - s0) W + s2 - s0) 2 + parity. */
EXPORT void F(face_keys)(const IDX *faces, i64 n, i64 w, i64 *out) {
    for (i64 i = 0; i < n; i++) {
        i64 s[3], par;
        sorted3((i64)faces[3 * i], (i64)faces[3 * i + 1], (i64)faces[3 * i + 2], s, &par);
        out[i] = ((s[0] * w + (s[1] - s[0])) * w + (s[2] - s[0])) * 2 + par;
    }
}

/* _node_kernel.edge_keys: the three directed edges of each triangle, (lo n + hi) 2 + (from > to). */
EXPORT void F(edge_keys)(const IDX *faces, i64 n_faces, i64 n, i64 *out) {
    for (i64 i = 0; i < n_faces; i++) {
        i64 v[3] = {(i64)faces[3 * i], (i64)faces[3 * i + 1], (i64)faces[3 * i + 2]};
        for (int k = 0; k < 3; k++) {
            i64 a = v[k], b = v[(k + 1) % 3];
            out[3 * i + k] = (imin(a, b) * n + imax(a, b)) * 2 + (a > b ? 1 : 0);
        }
    }
}

/* _node_kernel.mark_used, tets t0 .. t1 - 1 (threads racing on a mark all store 1). */
EXPORT void F(mark_used)(const IDX *tets, i64 t0, i64 t1, uint8_t *used) {
    for (i64 t = 4 * t0; t < 4 * t1; t++) used[tets[t]] = 1;
}

/* _quality_kernel.tet_measures, tets a .. b - 1 of the block starting at lo (outputs at t - lo). */
EXPORT int F(tet_measures)(const double *points, const IDX *tets, i64 lo, i64 a, i64 b, double *vol, double *min_dih, double *max_dih,
                           double *rr, double *ar) {
    double *X = malloc(9 * BLOCK * sizeof(double));
    if (!X) return -1;
    for (i64 s = a; s < b; s += BLOCK) {
        i64 k = b - s < BLOCK ? b - s : BLOCK;
        for (i64 i = 0; i < k; i++) {
            const IDX *t = tets + 4 * (s + i);
            const double *pa = points + 3 * (i64)t[0], *pb = points + 3 * (i64)t[1], *pc = points + 3 * (i64)t[2],
                         *pd = points + 3 * (i64)t[3];
            for (i64 j = 0; j < 3; j++) {
                X[j * BLOCK + i] = pb[j] - pa[j];
                X[(3 + j) * BLOCK + i] = pc[j] - pa[j];
                X[(6 + j) * BLOCK + i] = pd[j] - pa[j];
            }
        }
        measure_block(X, k, vol + (s - lo), min_dih + (s - lo), max_dih + (s - lo), rr + (s - lo), ar + (s - lo));
    }
    free(X);
    return 0;
}

/* geometry.signed_volumes, tets a .. b - 1: dot(b - a, cross(c - a, d - a)) / 6 (m³), as tet_measures. */
EXPORT void F(tet_volumes)(const double *points, const IDX *tets, i64 a, i64 b, double *out) {
    for (i64 s = a; s < b; s++) {
        const IDX *t = tets + 4 * s;
        const double *pa = points + 3 * (i64)t[0], *pb = points + 3 * (i64)t[1], *pc = points + 3 * (i64)t[2], *pd = points + 3 * (i64)t[3];
        double x1 = pb[0] - pa[0], y1 = pb[1] - pa[1], z1 = pb[2] - pa[2];
        double x2 = pc[0] - pa[0], y2 = pc[1] - pa[1], z2 = pc[2] - pa[2];
        double x3 = pd[0] - pa[0], y3 = pd[1] - pa[1], z3 = pd[2] - pa[2];
        out[s] = (x1 * (y2 * z3 - z2 * y3) + y1 * (z2 * x3 - x2 * z3) + z1 * (x2 * y3 - y2 * x3)) / 6.0;
    }
}

/* _quality_kernel.fix_angles: the thin tets' angles again by atan2 (after the caller's arccos). */
EXPORT void F(fix_angles)(const double *points, const IDX *tets, i64 lo, i64 n, const double *vol, double *min_dih, double *max_dih) {
    for (i64 i = 0; i < n; i++) {
        if (min_dih[i] < 0.5) {
            const IDX *t = tets + 4 * (lo + i);
            const double *pa = points + 3 * (i64)t[0], *pb = points + 3 * (i64)t[1], *pc = points + 3 * (i64)t[2],
                         *pd = points + 3 * (i64)t[3];
            thin_angles(pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2], pc[0] - pa[0], pc[1] - pa[1], pc[2] - pa[2], pd[0] - pa[0],
                        pd[1] - pa[1], pd[2] - pa[2], min_dih + i, max_dih + i);
        }
        if (!(vol[i] > 0)) min_dih[i] = 0.0;
    }
}

/* _text.int_lines: blocks b0 .. b1 - 1 of `block` rows (ncol columns), block b written from
 * b block width; each line starts with its number first + i and seps[0] when first >= 0, each
 * value has `add` added, and column j is followed by seps[sep_at[j] : sep_at[j + 1]]. */
EXPORT void F(int_blocks)(const IDX *rows, i64 n, i64 ncol, i64 first, i64 add, i64 block, i64 width, const uint8_t *seps, const i64 *sep_at,
                          uint8_t *buf, const uint8_t *pairs, i64 b0, i64 b1, i64 *lengths) {
    int c0 = first >= 0 ? 1 : 0;
    for (i64 b = b0; b < b1; b++) {
        i64 lo = b * block, hi = lo + block < n ? lo + block : n, start = lo * width, pos = start;
        for (i64 i = lo; i < hi; i++) {
            for (i64 j = 0; j < ncol + c0; j++) {
                i64 v = j < c0 ? first + i : (i64)rows[ncol * i + j - c0] + add;
                pos = put_int(buf, pos, v, pairs);
                for (i64 s = sep_at[j]; s < sep_at[j + 1]; s++) buf[pos++] = seps[s];
            }
        }
        lengths[b] = pos - start;
    }
}

#undef F
#undef CAT
#undef CAT_
