/* bakekit._meshkernels: the per-sample work of the mesh bake (bakekit/meshbake.py) in one pass, without the GIL.
 *
 * Why C: a texel's shading is ~200 floating-point operations spread over ~40 numpy passes, and Embree was fed
 * 16 rays a call through ctypes (about 1 us of Python a call, holding the GIL), so two threads could not run
 * the bake at once (CPU time = wall time, ~1.2 M rays/s) and each sample paid for many passes through memory.
 * Here one call shades a band of samples (shade_samples): interpolation of LOW's corner attributes, the ray
 * set-up, Embree's rtcIntersect8 (the function and the scene are handed over as addresses by bakekit.raycast,
 * from the Embree library embreex ships), the backface skips, HIGH's normal and the tangent-space encoding,
 * all with the GIL released; accumulate_texels averages a band's samples into the maps; raster_emit is the
 * per-sample half of the UV rasteriser, dilate the edge padding's rings, trace8 the bare packet loop.
 *
 * Every formula is the numpy reference's (bakekit.meshbake: _shade_band_numpy, HighScene.cast/shade,
 * encode_tangent_space*; bakekit.raycast.RayScene.cast/_skip_step; bakekit.raster.Rasteriser.band, dilate),
 * operation for operation and in the same order, and built with -ffp-contract=off (setup.py), so the results
 * are bit-identical to it; the tests compare the two on every option. Only the CPython C API and the buffer protocol are used (no numpy
 * headers): arrays arrive as C-contiguous buffers whose dtypes and lengths the Python caller fixes; the
 * lengths are checked here again.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define LANES 8
#define STRIDE 24 /* lanes-arrays per RTCRayHit8 packet: 21 used (the padding keeps the numpy path's layout) */
#define MAX_ATTR 32
#define MAX_BACKFACE_SKIPS 4
#define SKIP_ULPS 16.0

/* RTCRayHit8 (Embree 4) as lanes-arrays: ray org x y z, tnear, dir x y z, time, tfar, mask, id, flags;
 * hit Ng x y z, u, v, primID, geomID, instID, instPrimID. */
enum { F_OX = 0, F_TNEAR = 3, F_DX = 4, F_TIME = 7, F_TFAR = 8, F_MASK = 9, F_ID = 10, F_FLAGS = 11,
       F_NGX = 12, F_U = 15, F_V = 16, F_PRIM = 17 };

typedef void (*intersect_fn)(const int *valid, void *scene, void *rayhit, void *args);

typedef struct {
    float f[STRIDE][LANES];
} __attribute__((aligned(64))) packet_t;

/* Closest hits of n float32 rays, 8 consecutive rays a packet (the grouping bakekit.raycast uses, so the
 * same rays share a packet); padding lanes as there (origin 0, direction 1, tfar -1: inactive). */
static void trace(intersect_fn fn, void *scene, int64_t n, const float *org, const float *dir, const float *tnear,
                  const float *tfar, int32_t *prim, float *u, float *v, float *t, float *ng)
{
    static const int valid[LANES] __attribute__((aligned(32))) = {-1, -1, -1, -1, -1, -1, -1, -1}; /* Embree: 32-byte aligned */
    packet_t p;
    for (int64_t base = 0; base < n; base += LANES) {
        int m = (int)((n - base) < LANES ? (n - base) : LANES);
        for (int l = 0; l < LANES; l++) {
            int in = l < m;
            int64_t i = base + l;
            for (int c = 0; c < 3; c++) {
                p.f[F_OX + c][l] = in ? org[3 * i + c] : 0.0f;
                p.f[F_DX + c][l] = in ? dir[3 * i + c] : 1.0f;
            }
            p.f[F_TNEAR][l] = in && tnear ? tnear[i] : 0.0f;
            p.f[F_TIME][l] = 0.0f;
            p.f[F_TFAR][l] = in ? tfar[i] : -1.0f;
            ((uint32_t *)p.f[F_MASK])[l] = 0xFFFFFFFFu;
            ((uint32_t *)p.f[F_ID])[l] = 0;
            ((uint32_t *)p.f[F_FLAGS])[l] = 0;
            for (int c = 0; c < 5; c++)
                p.f[F_NGX + c][l] = 0.0f;
            for (int c = F_PRIM; c < STRIDE; c++)
                ((uint32_t *)p.f[c])[l] = 0xFFFFFFFFu;
        }
        fn(valid, scene, &p, NULL);
        for (int l = 0; l < m; l++) {
            int64_t i = base + l;
            prim[i] = ((int32_t *)p.f[F_PRIM])[l];
            u[i] = p.f[F_U][l];
            v[i] = p.f[F_V][l];
            t[i] = p.f[F_TFAR][l];
            for (int c = 0; c < 3; c++)
                ng[3 * i + c] = p.f[F_NGX + c][l];
        }
    }
}

/* bakekit.raycast.dot3: (a0 b0 + a1 b1) + a2 b2 */
static inline double dot3(const double *a, const double *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static inline float dot3f(const float *a, const float *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* bakekit.meshbake._cross */
static inline void cross3(const double *a, const double *b, double *out)
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* einsum("nk,nkc->nc") for one sample: sum_k w_k x[k][c], k = 0, 1, 2 in order, starting from 0 */
static inline void interpolate(const double *w, const double *x, int k, double *out)
{
    for (int c = 0; c < k; c++) {
        double s = 0.0;
        s += w[0] * x[c];
        s += w[1] * x[k + c];
        s += w[2] * x[2 * k + c];
        out[c] = s;
    }
}

/* bakekit.geometry.face_normals for one face: cross of the edges over its length (np.linalg.norm), 0 if none */
static void face_normal(const double *positions, const int64_t *face, double *out)
{
    const double *p0 = positions + 3 * face[0], *p1 = positions + 3 * face[1], *p2 = positions + 3 * face[2];
    double e1[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
    double e2[3] = {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]};
    double c[3];
    c[0] = e1[1] * e2[2] - e1[2] * e2[1];
    c[1] = e1[2] * e2[0] - e1[0] * e2[2];
    c[2] = e1[0] * e2[1] - e1[1] * e2[0];
    double len = sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
    for (int j = 0; j < 3; j++)
        out[j] = len > 0 ? c[j] / len : 0.0;
}

typedef struct {
    Py_buffer b;
    int held;
} buf_t;

/* A C-contiguous buffer of nbytes bytes (-1: any length); None is accepted when optional. */
static int get_buffer(PyObject *obj, buf_t *out, Py_ssize_t nbytes, int optional, int writable, const char *name)
{
    out->held = 0;
    if (obj == Py_None) {
        if (optional)
            return 0;
        PyErr_Format(PyExc_ValueError, "%s: a buffer is required", name);
        return -1;
    }
    if (PyObject_GetBuffer(obj, &out->b, writable ? (PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) : PyBUF_C_CONTIGUOUS) < 0)
        return -1;
    out->held = 1;
    if (nbytes >= 0 && out->b.len != nbytes) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, out->b.len, nbytes);
        return -1;
    }
    return 0;
}

static void release(buf_t *bufs, int n)
{
    for (int i = 0; i < n; i++)
        if (bufs[i].held)
            PyBuffer_Release(&bufs[i].b);
}

enum { SPACE_OBJECT = 0, SPACE_PER_PIXEL = 1, SPACE_PER_VERTEX = 2 };

/* shade_samples: see bakekit.meshbake._shade_band_kernel for the arguments (one place documents them). */
static PyObject *shade_samples(PyObject *self, PyObject *args)
{
    PyObject *o_tri, *o_bary, *o_rows, *o_attr, *o_lfn, *o_centre, *o_fmap, *o_hcn, *o_hpos, *o_hfaces;
    PyObject *o_value, *o_hit, *o_skipped, *o_degen;
    Py_ssize_t n_all, n_low_faces, k, n_high_faces, n_high_vertices, n_map;
    int space, cage_at, skip, face_mode;
    double front, rear, magnitude, epsilon;
    unsigned long long fn_addr, scene_addr;
    if (!PyArg_ParseTuple(args, "nOOOnnOiiddOKKOddinOnOOnOiOOOO", &n_all, &o_tri, &o_bary, &o_rows, &n_low_faces,
                          &k, &o_attr, &space, &cage_at, &front, &rear, &o_lfn, &fn_addr, &scene_addr, &o_centre,
                          &magnitude,
                          &epsilon, &skip, &n_map, &o_fmap, &n_high_faces, &o_hcn, &o_hpos, &n_high_vertices,
                          &o_hfaces, &face_mode, &o_value, &o_hit, &o_skipped, &o_degen))
        return NULL;
    /* the attributes each space reads: position, normal (6); tangent and its sign (10); per-vertex B (13) */
    const Py_ssize_t k_needed = space == SPACE_OBJECT ? 6 : space == SPACE_PER_PIXEL ? 10 : 13;
    if (k < k_needed || k > MAX_ATTR || n_all < 0 || space < SPACE_OBJECT || space > SPACE_PER_VERTEX
        || (cage_at >= 0 && cage_at + 3 > k) || (n_map < 0 && o_fmap != Py_None)) {
        PyErr_SetString(PyExc_ValueError, "shade_samples: bad attribute count, space, cage columns, sample count "
                                          "or face map");
        return NULL;
    }
    buf_t bufs[13];
    memset(bufs, 0, sizeof(bufs));
    int nb = 13;
    Py_ssize_t n = n_all;
    int ok = get_buffer(o_tri, &bufs[0], n_all * 8, 0, 0, "triangle") == 0
             && get_buffer(o_bary, &bufs[1], n_all * 24, 0, 0, "bary") == 0
             && get_buffer(o_rows, &bufs[2], -1, 1, 0, "rows") == 0
             && get_buffer(o_attr, &bufs[3], n_low_faces * 3 * k * 8, 0, 0, "corner_attr") == 0
             && get_buffer(o_lfn, &bufs[4], n_low_faces * 24, 0, 0, "low_face_normals") == 0
             && get_buffer(o_fmap, &bufs[5], n_map * 8, n_map < 0, 0, "face_map") == 0
             && get_buffer(o_hcn, &bufs[6], n_high_vertices * 24, face_mode, 0, "high_normals") == 0
             && get_buffer(o_hpos, &bufs[7], n_high_vertices * 24, 0, 0, "high_positions") == 0
             && get_buffer(o_hfaces, &bufs[8], n_high_faces * 24, 0, 0, "high_faces") == 0
             && get_buffer(o_value, &bufs[9], n_all * 24, 0, 1, "value") == 0
             && get_buffer(o_hit, &bufs[10], n_all, 0, 1, "hit") == 0
             && get_buffer(o_skipped, &bufs[11], n_all * 8, 0, 1, "skipped") == 0
             && get_buffer(o_degen, &bufs[12], n_all, 0, 1, "degenerate") == 0;
    if (!ok) {
        release(bufs, nb);
        return NULL;
    }
    const int64_t *rows = bufs[2].held ? (const int64_t *)bufs[2].b.buf : NULL;
    if (rows) {
        if (bufs[2].b.len % 8) {
            PyErr_SetString(PyExc_ValueError, "rows: not int64");
            release(bufs, nb);
            return NULL;
        }
        n = bufs[2].b.len / 8;
        for (Py_ssize_t j = 0; j < n; j++)
            if (rows[j] < 0 || rows[j] >= n_all) {
                PyErr_SetString(PyExc_IndexError, "rows: index out of range");
                release(bufs, nb);
                return NULL;
            }
    }
    const int64_t *tri = (const int64_t *)bufs[0].b.buf;
    for (Py_ssize_t j = 0; j < n; j++) {
        int64_t i = rows ? rows[j] : j;
        if (tri[i] < 0 || tri[i] >= n_low_faces) {
            PyErr_SetString(PyExc_IndexError, "triangle: LOW face index out of range");
            release(bufs, nb);
            return NULL;
        }
    }
    const double *centre_v = NULL;
    double centre[3];
    {
        PyObject *seq = PySequence_Fast(o_centre, "centre: a sequence of 3 floats");
        if (!seq || PySequence_Fast_GET_SIZE(seq) != 3) {
            Py_XDECREF(seq);
            if (!PyErr_Occurred())
                PyErr_SetString(PyExc_ValueError, "centre: 3 floats");
            release(bufs, nb);
            return NULL;
        }
        for (int c = 0; c < 3; c++)
            centre[c] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, c));
        Py_DECREF(seq);
        if (PyErr_Occurred()) {
            release(bufs, nb);
            return NULL;
        }
        centre_v = centre;
    }
    intersect_fn fn = (intersect_fn)(uintptr_t)fn_addr;
    void *scene = (void *)(uintptr_t)scene_addr;
    const int64_t n_limit = scene ? (n_map >= 0 ? n_map : n_high_faces) : 0;

    /* per-sample working arrays, carved from one block: the 8-byte types first, so every array is aligned */
    const size_t m = (size_t)(n ? n : 1);
    const size_t n_doubles = m * ((size_t)k + 3 + 3 + 3 + 1 + 1 + 1 + 1), n_int64 = m;
    const size_t n_floats = m * (3 + 3 + 1 + 1 + 1 + 1 + 3 + 3 + 3 + 1 + 1 + 1 + 1 + 3), n_int32 = 2 * m;
    char *work = malloc(8 * (n_doubles + n_int64) + 4 * (n_floats + n_int32));
    if (!work) {
        release(bufs, nb);
        return PyErr_NoMemory();
    }
    double *dp = (double *)work;
    double *attr = dp; dp += m * (size_t)k;
    double *nhat = dp; dp += 3 * m;
    double *local = dp; dp += 3 * m;
    double *dir64 = dp; dp += 3 * m;
    double *len64 = dp; dp += m;
    double *t64 = dp; dp += m;
    double *s_trav = dp; dp += m; /* skip rounds: compacted rays */
    double *s_rem = dp; dp += m;
    int64_t *back = (int64_t *)dp;
    float *fp = (float *)(back + m);
    float *org32 = fp; fp += 3 * m;
    float *dir32 = fp; fp += 3 * m;
    float *len32 = fp; fp += m;
    float *u32 = fp; fp += m;
    float *v32 = fp; fp += m;
    float *t32 = fp; fp += m;
    float *ng32 = fp; fp += 3 * m;
    float *s_org = fp; fp += 3 * m;
    float *s_dir = fp; fp += 3 * m;
    float *s_len = fp; fp += m;
    float *s_u = fp; fp += m;
    float *s_v = fp; fp += m;
    float *s_t = fp; fp += m;
    float *s_ng = fp; fp += 3 * m;
    int32_t *prim = (int32_t *)fp;
    int32_t *s_prim = prim + m;
    const double *bary = (const double *)bufs[1].b.buf;
    const double *corner_attr = (const double *)bufs[3].b.buf;
    const double *lfn = (const double *)bufs[4].b.buf;
    const int64_t *fmap = bufs[5].held ? (const int64_t *)bufs[5].b.buf : NULL;
    const double *hcn = bufs[6].held ? (const double *)bufs[6].b.buf : NULL;
    const double *hpos = (const double *)bufs[7].b.buf;
    const int64_t *hfaces = (const int64_t *)bufs[8].b.buf;
    double *value = (double *)bufs[9].b.buf;
    uint8_t *hit = (uint8_t *)bufs[10].b.buf;
    int64_t *skipped = (int64_t *)bufs[11].b.buf;
    uint8_t *degen_out = (uint8_t *)bufs[12].b.buf;
    const double eps32 = 1.1920928955078125e-07; /* float(np.finfo(np.float32).eps) */
    int bad_prim = 0;

    Py_BEGIN_ALLOW_THREADS
    /* 1. LOW at each sample and its ray (meshbake._shade_band) */
    for (Py_ssize_t j = 0; j < n; j++) {
        int64_t i = rows ? rows[j] : j;
        int64_t f = tri[i];
        double *a = attr + (size_t)j * k;
        interpolate(bary + 3 * i, corner_attr + (size_t)f * 3 * k, (int)k, a);
        const double *p = a, *nl = a + 3;
        double length = sqrt(dot3(nl, nl));
        int bad_normal = !(length > 1e-12);
        double *nh = nhat + 3 * j;
        for (int c = 0; c < 3; c++)
            nh[c] = bad_normal ? lfn[3 * f + c] : nl[c] / length;
        double org[3], d[3], len;
        if (cage_at < 0) {
            for (int c = 0; c < 3; c++) {
                org[c] = p[c] + front * nh[c];
                d[c] = -nh[c];
            }
            len = front + rear;
        } else {
            const double *cg = a + cage_at;
            double to_low[3] = {p[0] - cg[0], p[1] - cg[1], p[2] - cg[2]};
            double dist = sqrt(dot3(to_low, to_low));
            int far = dist > 1e-12;
            for (int c = 0; c < 3; c++) {
                d[c] = far ? to_low[c] / dist : -nh[c];
                org[c] = cg[c];
            }
            len = dist + rear;
        }
        /* RayScene.cast: Embree's frame, rounded once to float32 */
        for (int c = 0; c < 3; c++) {
            local[3 * j + c] = org[c] - centre_v[c];
            dir64[3 * j + c] = d[c];
            org32[3 * j + c] = (float)local[3 * j + c];
            dir32[3 * j + c] = (float)d[c];
        }
        len64[j] = len;
        len32[j] = (float)len;
    }
    /* 2. Embree */
    if (scene)
        trace(fn, scene, n, org32, dir32, NULL, len32, prim, u32, v32, t32, ng32);
    else
        for (Py_ssize_t j = 0; j < n; j++) {
            prim[j] = -1;
            u32[j] = v32[j] = 0.0f;
            t32[j] = len32[j];
            ng32[3 * j] = ng32[3 * j + 1] = ng32[3 * j + 2] = 0.0f;
        }
    for (Py_ssize_t j = 0; j < n; j++) {
        if (prim[j] >= n_limit)
            bad_prim = 1, prim[j] = -1;
        t64[j] = (double)t32[j];
        skipped[rows ? rows[j] : j] = 0;
    }
    /* 3. backface skips (RayScene.cast, backfaces="skip") */
    if (skip && scene) {
        int64_t nback = 0;
        for (Py_ssize_t j = 0; j < n; j++)
            if (prim[j] >= 0 && dot3f(ng32 + 3 * j, dir32 + 3 * j) > 0)
                back[nback++] = j;
        for (int attempt = 0; attempt <= MAX_BACKFACE_SKIPS && nback; attempt++) {
            if (attempt == MAX_BACKFACE_SKIPS) {
                for (int64_t q = 0; q < nback; q++)
                    prim[back[q]] = -1;
                break;
            }
            for (int64_t q = 0; q < nback; q++) {
                int64_t j = back[q];
                skipped[rows ? rows[j] : j] += 1;
                const double *lo = local + 3 * j;
                double m = fabs(lo[0]);
                if (fabs(lo[1]) > m) m = fabs(lo[1]);
                if (fabs(lo[2]) > m) m = fabs(lo[2]);
                double ulp = (magnitude > m ? magnitude : m) * eps32;
                double ng[3] = {ng32[3 * j], ng32[3 * j + 1], ng32[3 * j + 2]};
                double dd[3] = {dir32[3 * j], dir32[3 * j + 1], dir32[3 * j + 2]};
                double nl = sqrt(dot3(ng, ng));
                double cosv = fabs(dot3(ng, dd)) / (nl > 1e-300 ? nl : 1e-300);
                double step = SKIP_ULPS * ulp / (cosv > 1e-3 ? cosv : 1e-3);
                if (!(step >= epsilon) && !isnan(step)) /* np.maximum(epsilon, step): NaN propagates */
                    step = epsilon;
                double travelled = t64[j] + step;
                double remaining = len64[j] - travelled;
                s_trav[q] = travelled;
                s_rem[q] = remaining;
                for (int c = 0; c < 3; c++) {
                    s_org[3 * q + c] = (float)(lo[c] + travelled * dir64[3 * j + c]);
                    s_dir[3 * q + c] = dir32[3 * j + c];
                }
                s_len[q] = (float)(remaining > 0.0 ? remaining : (isnan(remaining) ? remaining : 0.0));
            }
            trace(fn, scene, nback, s_org, s_dir, NULL, s_len, s_prim, s_u, s_v, s_t, s_ng);
            int64_t next = 0;
            for (int64_t q = 0; q < nback; q++) {
                int64_t j = back[q];
                int32_t pr = s_prim[q] >= n_limit ? (bad_prim = 1, -1) : s_prim[q];
                prim[j] = s_rem[q] > 0 ? pr : -1;
                u32[j] = s_u[q];
                v32[j] = s_v[q];
                t64[j] = s_trav[q] + (double)s_t[q];
                for (int c = 0; c < 3; c++)
                    ng32[3 * j + c] = s_ng[3 * q + c];
                if (prim[j] >= 0 && dot3f(s_ng + 3 * q, dir32 + 3 * j) > 0)
                    back[next++] = j;
            }
            nback = next;
        }
    }
    /* 4. HIGH's normal at the hit, encoded in the output space */
    for (Py_ssize_t j = 0; j < n; j++) {
        int64_t i = rows ? rows[j] : j;
        double *out = value + 3 * i;
        const double *nh = nhat + 3 * j;
        int is_hit = prim[j] >= 0 && n_high_faces > 0;
        hit[i] = (uint8_t)is_hit;
        degen_out[i] = 0;
        double nobj[3] = {nh[0], nh[1], nh[2]};
        if (is_hit) {
            int64_t h = fmap ? fmap[prim[j]] : prim[j];
            if (h < 0 || h >= n_high_faces || hfaces[3 * h] < 0 || hfaces[3 * h] >= n_high_vertices
                || hfaces[3 * h + 1] < 0 || hfaces[3 * h + 1] >= n_high_vertices || hfaces[3 * h + 2] < 0
                || hfaces[3 * h + 2] >= n_high_vertices) {
                bad_prim = 1;
                h = 0;
                is_hit = 0;
                hit[i] = 0;
            }
            double u64 = (double)u32[j], v64 = (double)v32[j];
            double b[3] = {1.0 - u64 - v64, u64, v64};
            double nn[3];
            int fallback = face_mode;
            if (!face_mode) {
                const int64_t *hf = hfaces + 3 * h;
                double corner[9];
                for (int q = 0; q < 3; q++)
                    for (int c = 0; c < 3; c++)
                        corner[3 * q + c] = hcn[3 * hf[q] + c];
                interpolate(b, corner, 3, nn);
                double length = sqrt(dot3(nn, nn));
                int okl = length > 1e-12;
                for (int c = 0; c < 3; c++)
                    nobj[c] = nn[c] / (okl ? length : 1.0);
                fallback = !okl;
            }
            if (fallback)
                face_normal(hpos, hfaces + 3 * h, nobj);
        }
        if (space == SPACE_OBJECT) {
            out[0] = nobj[0], out[1] = nobj[1], out[2] = nobj[2];
            continue;
        }
        const double *a = attr + (size_t)j * k;
        const double *nl = a + 3, *tt_ = a + 6;
        double x[3];
        int degenerate;
        if (space == SPACE_PER_PIXEL) { /* encode_tangent_space_per_pixel */
            double w = a[9];
            double nt_ = dot3(nobj, tt_), nn_ = dot3(nobj, nl);
            double tt = dot3(tt_, tt_), nn = dot3(nl, nl), tn = dot3(tt_, nl);
            double d = tt * nn - tn * tn;
            degenerate = !(d > 1e-12 * tt * nn) || !(fabs(w) > 0);
            double cr[3];
            cross3(nl, tt_, cr);
            x[0] = nt_ * nn - nn_ * tn;
            x[1] = dot3(nobj, cr) / (degenerate ? 1.0 : w);
            x[2] = nn_ * tt - nt_ * tn;
        } else { /* encode_tangent_space with the per-vertex B */
            const double *bb = a + 10;
            double bn[3], nt[3], tb[3];
            cross3(bb, nl, bn);
            cross3(nl, tt_, nt);
            cross3(tt_, bb, tb);
            double det = dot3(tt_, bn);
            x[0] = dot3(nobj, bn);
            x[1] = dot3(nobj, nt);
            x[2] = dot3(nobj, tb);
            double scale = sqrt(dot3(tt_, tt_) * dot3(bb, bb) * dot3(nl, nl));
            degenerate = !(fabs(det) > 1e-12 * scale) || !(scale > 0);
            for (int c = 0; c < 3; c++)
                x[c] /= (degenerate ? 1.0 : det);
        }
        double length = sqrt(dot3(x, x));
        degenerate |= !(length > 0) || !isfinite(length);
        for (int c = 0; c < 3; c++)
            x[c] /= (degenerate ? 1.0 : length);
        if (degenerate || !is_hit)
            x[0] = 0.0, x[1] = 0.0, x[2] = 1.0;
        degen_out[i] = (uint8_t)(degenerate && is_hit);
        out[0] = x[0], out[1] = x[1], out[2] = x[2];
    }
    Py_END_ALLOW_THREADS

    free(work);
    release(bufs, nb);
    if (bad_prim) {
        PyErr_SetString(PyExc_RuntimeError, "shade_samples: a hit outside HIGH (an Embree primitive or a face index out of range)");
        return NULL;
    }
    Py_RETURN_NONE;
}

/* accumulate_texels: meshbake._shade_band's average of each texel's samples (texel ids ascending). */
static PyObject *accumulate_texels(PyObject *self, PyObject *args)
{
    PyObject *o_texel, *o_value, *o_hit, *o_inside, *o_normals, *o_covered, *o_missed;
    Py_ssize_t n, texels;
    int samples;
    if (!PyArg_ParseTuple(args, "nOOOOinOOO", &n, &o_texel, &o_value, &o_hit, &o_inside, &samples, &texels,
                          &o_normals, &o_covered, &o_missed))
        return NULL;
    buf_t bufs[7];
    memset(bufs, 0, sizeof(bufs));
    int ok = samples >= 1 && get_buffer(o_texel, &bufs[0], n * 8, 0, 0, "texel") == 0
             && get_buffer(o_value, &bufs[1], n * 24, 0, 0, "value") == 0
             && get_buffer(o_hit, &bufs[2], n, 0, 0, "hit") == 0
             && get_buffer(o_inside, &bufs[3], n, 0, 0, "inside") == 0
             && get_buffer(o_normals, &bufs[4], texels * 12, 0, 1, "normals") == 0
             && get_buffer(o_covered, &bufs[5], texels * 4, 0, 1, "covered") == 0
             && get_buffer(o_missed, &bufs[6], texels * 4, 0, 1, "missed") == 0;
    if (!ok) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "accumulate_texels: samples must be >= 1");
        release(bufs, 7);
        return NULL;
    }
    const int64_t *texel = (const int64_t *)bufs[0].b.buf;
    for (Py_ssize_t i = 0; i < n; i++)
        if (texel[i] < 0 || texel[i] >= texels || (i && texel[i] < texel[i - 1])) {
            PyErr_SetString(PyExc_ValueError, "texel: ids must be ascending and inside the map");
            release(bufs, 7);
            return NULL;
        }
    const double *value = (const double *)bufs[1].b.buf;
    const uint8_t *hit = (const uint8_t *)bufs[2].b.buf, *inside = (const uint8_t *)bufs[3].b.buf;
    float *normals = (float *)bufs[4].b.buf, *covered = (float *)bufs[5].b.buf, *missed = (float *)bufs[6].b.buf;
    Py_BEGIN_ALLOW_THREADS
    if (samples == 1) {
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t t = texel[i];
            for (int c = 0; c < 3; c++)
                normals[3 * t + c] = (float)value[3 * i + c];
            covered[t] = (float)(inside[i] ? 1.0f : 0.0f) / 1.0f;
            missed[t] = (float)(hit[i] ? 0.0f : 1.0f) / 1.0f;
        }
    } else {
        for (Py_ssize_t a = 0; a < n;) {
            Py_ssize_t b = a + 1;
            while (b < n && texel[b] == texel[a])
                b++;
            double s[3] = {value[3 * a], value[3 * a + 1], value[3 * a + 2]};
            float ins = inside[a] ? 1.0f : 0.0f, mis = hit[a] ? 0.0f : 1.0f;
            for (Py_ssize_t q = a + 1; q < b; q++) {
                for (int c = 0; c < 3; c++)
                    s[c] += value[3 * q + c];
                ins += inside[q] ? 1.0f : 0.0f;
                mis += hit[q] ? 0.0f : 1.0f;
            }
            double length = sqrt(dot3(s, s));
            int okl = length > 1e-12;
            int64_t t = texel[a];
            for (int c = 0; c < 3; c++)
                normals[3 * t + c] = (float)(okl ? s[c] / length : (c == 2 ? 1.0 : 0.0));
            covered[t] = ins / (float)samples;
            missed[t] = mis / (float)samples;
            a = b;
        }
    }
    Py_END_ALLOW_THREADS
    release(bufs, 7);
    Py_RETURN_NONE;
}

/* trace8(fn, scene, n, origins f32 (n, 3), directions f32 (n, 3), tnear f32 (n,) or None, tfar f32 (n,),
 *         out primID i32 (n,), u f32, v f32, tfar f32 (n,), Ng f32 (n, 3)): bakekit.raycast._EmbreePackets.run's
 * packet loop, without the GIL. */
static PyObject *trace8(PyObject *self, PyObject *args)
{
    unsigned long long fn_addr, scene_addr;
    Py_ssize_t n;
    PyObject *o[9];
    if (!PyArg_ParseTuple(args, "KKnOOOOOOOOO", &fn_addr, &scene_addr, &n, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8]))
        return NULL;
    buf_t b[9];
    memset(b, 0, sizeof(b));
    static const char *names[9] = {"origins", "directions", "tnear", "tfar", "primID", "u", "v", "t", "Ng"};
    Py_ssize_t sizes[9] = {n * 12, n * 12, n * 4, n * 4, n * 4, n * 4, n * 4, n * 4, n * 12};
    if (!fn_addr || !scene_addr || n < 0) {
        PyErr_SetString(PyExc_ValueError, "trace8: no Embree function or scene");
        return NULL;
    }
    for (int i = 0; i < 9; i++)
        if (get_buffer(o[i], &b[i], sizes[i], i == 2, i >= 4, names[i]) < 0) {
            release(b, 9);
            return NULL;
        }
    Py_BEGIN_ALLOW_THREADS
    trace((intersect_fn)(uintptr_t)fn_addr, (void *)(uintptr_t)scene_addr, n, b[0].b.buf, b[1].b.buf,
          b[2].held ? b[2].b.buf : NULL, b[3].b.buf, b[4].b.buf, b[5].b.buf, b[6].b.buf, b[7].b.buf, b[8].b.buf);
    Py_END_ALLOW_THREADS
    release(b, 9);
    Py_RETURN_NONE;
}

/* raster_emit: the per-sample half of bakekit.raster.Rasteriser.band (its numpy code is the reference).
 * Arguments: P (the band's (triangle, sample row) pairs), n (strata per axis), S = n^2, width, row0, the band's
 * sample slots, T (live triangles); per pair: slot (P,) int64, triangle (P,) int64, row (P,) int64, stratum row
 * j (P,) int64, first and last column per sub-column (P, n) int64, flat_ok (P,) bool; per live triangle the
 * weight planes a, b, g (T, 3) float64; sub (n,) float64 the stratum centres; slot_of (F,) int64 (face -> slot,
 * -1 dead); outputs of capacity `slots`: texel, sample, triangle (int64), bary (., 3) float64, inside (bool),
 * in texel order.
 * Returns (samples written, overlapped claims). */
static PyObject *raster_emit(PyObject *self, PyObject *args)
{
    Py_ssize_t P, n, S, width, row0, slots, T, F;
    PyObject *o[17];
    if (!PyArg_ParseTuple(args, "nnnnnnnnOOOOOOOOOOOOOOOOO", &P, &n, &S, &width, &row0, &slots, &T, &F, &o[0], &o[1],
                          &o[2], &o[3], &o[4], &o[5], &o[6], &o[7], &o[8], &o[9], &o[10], &o[11], &o[12], &o[13],
                          &o[14], &o[15], &o[16]))
        return NULL;
    if (n < 1 || n > 64 || S != n * n || width < 1 || P < 0 || slots < 0 || slots % S != 0 || T < 0 || F < 0
        || row0 < 0 || width > INT32_MAX) {
        PyErr_SetString(PyExc_ValueError, "raster_emit: bad sizes");
        return NULL;
    }
    buf_t b[17];
    memset(b, 0, sizeof(b));
    static const char *names[17] = {"slot", "triangle", "row", "j", "c_first", "c_last", "flat_ok", "a", "b", "g",
                                    "sub", "slot_of", "texel", "sample", "tri_out", "bary", "inside"};
    Py_ssize_t sizes[17] = {P * 8, P * 8, P * 8, P * 8, P * n * 8, P * n * 8, P, T * 24, T * 24, T * 24, n * 8,
                            F * 8, slots * 8, slots * 8, slots * 8, slots * 24, slots};
    for (int i = 0; i < 17; i++)
        if (get_buffer(o[i], &b[i], sizes[i], 0, i >= 12, names[i]) < 0) {
            release(b, 17);
            return NULL;
        }
    const int64_t *slot = b[0].b.buf, *triangle = b[1].b.buf, *row = b[2].b.buf, *jj = b[3].b.buf;
    const int64_t *c_first = b[4].b.buf, *c_last = b[5].b.buf, *slot_of = b[11].b.buf;
    const uint8_t *flat_ok = b[6].b.buf;
    const double *pa = b[7].b.buf, *pb = b[8].b.buf, *pg = b[9].b.buf, *sub = b[10].b.buf;
    int64_t *texel_out = b[12].b.buf, *sample_out = b[13].b.buf, *tri_out = b[14].b.buf;
    double *bary_out = b[15].b.buf;
    uint8_t *inside_out = b[16].b.buf;
    /* validate */
    for (Py_ssize_t p = 0; p < P; p++) {
        if (slot[p] < 0 || slot[p] >= T || jj[p] < 0 || jj[p] >= n || row[p] < row0
            || row[p] - row0 >= slots / S / width
            || triangle[p] < 0 || triangle[p] >= F || slot_of[triangle[p]] != slot[p]) {
            PyErr_SetString(PyExc_IndexError, "raster_emit: a pair outside the band or the triangles");
            release(b, 17);
            return NULL;
        }
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t c0 = c_first[p * n + i], c1 = c_last[p * n + i];
            if (flat_ok[p] && c1 >= c0) {
                int64_t last = (((row[p] - row0) * width + c1) * S) + jj[p] * n + i;
                if (c0 < 0 || c1 >= width || last >= slots) {
                    PyErr_SetString(PyExc_IndexError, "raster_emit: a span outside the band");
                    release(b, 17);
                    return NULL;
                }
            }
        }
    }
    const int64_t big = INT64_MAX;
    int64_t *owner = malloc(sizeof(int64_t) * (size_t)(slots ? slots : 1));
    uint8_t *inside = malloc((size_t)(slots ? slots : 1));
    if (!owner || !inside) {
        free(owner);
        free(inside);
        release(b, 17);
        return PyErr_NoMemory();
    }
    int64_t overlapped = 0, count = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t q = 0; q < slots; q++)
        owner[q] = big;
    /* the lowest triangle index owns a sample */
    for (Py_ssize_t p = 0; p < P; p++) {
        if (!flat_ok[p])
            continue;
        int64_t base = (row[p] - row0) * width;
        for (Py_ssize_t i = 0; i < n; i++)
            for (int64_t c = c_first[p * n + i]; c <= c_last[p * n + i]; c++) {
                int64_t key = (base + c) * S + jj[p] * n + i;
                if (triangle[p] < owner[key])
                    owner[key] = triangle[p];
            }
    }
    /* extra claims strictly inside another triangle count as overlaps */
    for (Py_ssize_t p = 0; p < P; p++) {
        if (!flat_ok[p])
            continue;
        int64_t base = (row[p] - row0) * width;
        const double *a = pa + 3 * slot[p], *bb = pb + 3 * slot[p], *g = pg + 3 * slot[p];
        double y = (double)row[p] + sub[jj[p]];
        for (Py_ssize_t i = 0; i < n; i++)
            for (int64_t c = c_first[p * n + i]; c <= c_last[p * n + i]; c++) {
                int64_t key = (base + c) * S + jj[p] * n + i;
                if (owner[key] == triangle[p])
                    continue;
                double x = (double)c + sub[i];
                int all = 1;
                for (int k = 0; k < 3; k++)
                    all &= (a[k] * x + (bb[k] * y + g[k])) > 1e-9;
                overlapped += all;
            }
    }
    for (Py_ssize_t q = 0; q < slots; q++)
        inside[q] = owner[q] != big;
    if (S > 1) /* extrapolate the missing samples of partly covered texels on the first covering triangle */
        for (Py_ssize_t t0 = 0; t0 < slots; t0 += S) {
            int64_t first = big;
            int missing = 0;
            for (Py_ssize_t s = 0; s < S; s++) {
                if (owner[t0 + s] < first)
                    first = owner[t0 + s];
                missing |= owner[t0 + s] == big;
            }
            if (first != big && missing)
                for (Py_ssize_t s = 0; s < S; s++)
                    if (owner[t0 + s] == big)
                        owner[t0 + s] = first;
        }
    for (Py_ssize_t q = 0; q < slots; q++) {
        if (owner[q] == big)
            continue;
        int64_t tex_local = q / S, s = q % S;
        int64_t rr = row0 + tex_local / width, cc = tex_local % width;
        int64_t sl = slot_of[owner[q]];
        const double *a = pa + 3 * sl, *bb = pb + 3 * sl, *g = pg + 3 * sl;
        double x = (double)cc + sub[s % n], y = (double)rr + sub[s / n];
        double *w = bary_out + 3 * count;
        for (int k = 0; k < 3; k++) {
            w[k] = a[k] * x + (bb[k] * y + g[k]);
            if (inside[q] && !(w[k] >= 0.0) && !isnan(w[k])) /* np.maximum(bary, 0, where=inside) */
                w[k] = 0.0;
        }
        double sum = w[0] + w[1] + w[2];
        for (int k = 0; k < 3; k++)
            w[k] /= sum;
        texel_out[count] = tex_local + row0 * width;
        sample_out[count] = s;
        inside_out[count] = inside[q];
        tri_out[count] = owner[q];
        count++;
    }
    Py_END_ALLOW_THREADS
    free(owner);
    free(inside);
    release(b, 17);
    return Py_BuildValue("LL", (long long)count, (long long)overlapped);
}

/* dilate(values f32 (H*W*C) in place, filled bool (H*W) in place, H, W, C, iterations, front int64 (K,)):
 * bakekit.raster.dilate's rings (its numpy code is the reference): each ring gives every front texel the
 * mean of its filled 8-neighbours (sum_n w_n v_n in the neighbour order, w_n 0 or 1, out-of-map neighbours
 * read texel 0 with weight 0, as there), all computed before any is written; the next front is the set
 * of the ring's unfilled in-map neighbours (numpy's is sorted; the order changes no value). */
static PyObject *dilate(PyObject *self, PyObject *args)
{
    PyObject *o_values, *o_filled, *o_front;
    Py_ssize_t h, w, c, iterations;
    if (!PyArg_ParseTuple(args, "OOnnnnO", &o_values, &o_filled, &h, &w, &c, &iterations, &o_front))
        return NULL;
    if (h < 1 || w < 1 || c < 1 || c > 64 || iterations < 0) {
        PyErr_SetString(PyExc_ValueError, "dilate: bad sizes");
        return NULL;
    }
    buf_t b[3];
    memset(b, 0, sizeof(b));
    if (get_buffer(o_values, &b[0], h * w * c * 4, 0, 1, "values") < 0
        || get_buffer(o_filled, &b[1], h * w, 0, 1, "filled") < 0
        || get_buffer(o_front, &b[2], -1, 0, 0, "front") < 0) {
        release(b, 3);
        return NULL;
    }
    Py_ssize_t k = b[2].b.len / 8;
    const int64_t *first = b[2].b.buf;
    for (Py_ssize_t i = 0; i < k; i++)
        if (first[i] < 0 || first[i] >= h * w || (i && first[i] <= first[i - 1])) {
            PyErr_SetString(PyExc_ValueError, "dilate: the front must be ascending texels of the map");
            release(b, 3);
            return NULL;
        }
    float *values = b[0].b.buf;
    uint8_t *filled = b[1].b.buf;
    size_t cap = (size_t)(k > 0 ? k : 1);
    int64_t *front = malloc(sizeof(int64_t) * cap);
    float *fresh = malloc(sizeof(float) * cap * (size_t)c);
    int64_t *next = malloc(sizeof(int64_t) * cap * 8);
    uint8_t *queued = calloc((size_t)(h * w), 1);
    if (!front || !fresh || !next || !queued) {
        free(front); free(fresh); free(next); free(queued);
        release(b, 3);
        return PyErr_NoMemory();
    }
    memcpy(front, first, sizeof(int64_t) * (size_t)k);
    static const int dr[8] = {-1, -1, -1, 0, 0, 1, 1, 1}, dc[8] = {-1, 0, 1, -1, 1, -1, 0, 1};
    int failed = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t ring = 0; ring < iterations && k > 0 && !failed; ring++) {
        if ((size_t)k > cap) { /* grow the ring buffers */
            cap = (size_t)k;
            float *f2 = realloc(fresh, sizeof(float) * cap * (size_t)c);
            int64_t *n2 = realloc(next, sizeof(int64_t) * cap * 8);
            if (!f2 || !n2) {
                fresh = f2 ? f2 : fresh;
                next = n2 ? n2 : next;
                failed = 1;
                break;
            }
            fresh = f2, next = n2;
        }
        Py_ssize_t m = 0;
        for (Py_ssize_t i = 0; i < k; i++) {
            int64_t t = front[i], r = t / w, col = t % w;
            float total[64], count = 0.0f;
            for (Py_ssize_t q = 0; q < c; q++)
                total[q] = 0.0f;
            for (int n = 0; n < 8; n++) {
                int64_t nr = r + dr[n], nc = col + dc[n];
                int in = nr >= 0 && nr < h && nc >= 0 && nc < w;
                int64_t idx = in ? nr * w + nc : 0;
                float weight = (filled[idx] && in) ? 1.0f : 0.0f;
                for (Py_ssize_t q = 0; q < c; q++)
                    total[q] += weight * values[idx * c + q];
                count += weight;
                if (in)
                    next[m++] = idx;
            }
            float denominator = count > 1.0f ? count : 1.0f;
            for (Py_ssize_t q = 0; q < c; q++)
                fresh[i * c + q] = total[q] / denominator;
        }
        for (Py_ssize_t i = 0; i < k; i++) {
            memcpy(values + front[i] * c, fresh + i * c, sizeof(float) * (size_t)c);
            filled[front[i]] = 1;
        }
        /* the next front: the unfilled neighbours, once each, in the order found (a texel's new value
         * depends only on the texels filled before its ring, so the order changes no bit; no sort). A texel
         * queued here is filled by the next ring, so it is never a candidate again and `queued` needs no
         * clearing. */
        Py_ssize_t unique = 0;
        for (Py_ssize_t i = 0; i < m; i++) {
            int64_t t = next[i];
            if (!filled[t] && !queued[t]) {
                queued[t] = 1;
                next[unique++] = t;
            }
        }
        if ((size_t)unique > cap) {
            int64_t *f2 = realloc(front, sizeof(int64_t) * (size_t)unique);
            if (!f2) {
                failed = 1;
                break;
            }
            front = f2;
        }
        memcpy(front, next, sizeof(int64_t) * (size_t)unique);
        k = unique;
    }
    Py_END_ALLOW_THREADS
    free(front); free(fresh); free(next); free(queued);
    release(b, 3);
    if (failed)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"dilate", dilate, METH_VARARGS, "Edge padding's rings on a float32 image, in place (see bakekit.raster)."},
    {"raster_emit", raster_emit, METH_VARARGS, "The samples of a band of the UV rasteriser (see bakekit.raster)."},
    {"trace8", trace8, METH_VARARGS, "Closest hits of float32 rays in 8-ray packets (see bakekit.raycast)."},
    {"shade_samples", shade_samples, METH_VARARGS, "Shade a band of mesh-bake samples (see bakekit.meshbake)."},
    {"accumulate_texels", accumulate_texels, METH_VARARGS, "Average each texel's samples into the maps."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_meshkernels",
                                    "The mesh bake's per-sample kernels (see bakekit/meshbake.py).", -1, methods};

PyMODINIT_FUNC PyInit__meshkernels(void)
{
    return PyModule_Create(&module);
}
