/* The one scan over an OBJ (or an ASCII PLY element's) bytes that numpy cannot do at I/O speed.
 *
 * bakekit.io.obj keeps every rule of the format (its module docstring): this file only finds the lines
 * and numbers the rules are about, for the files it can prove it reads exactly as bakekit's reference
 * parser (the numpy one in bakekit/io/obj.py) does. Anything else, a token that is not a plain decimal
 * number, a control byte, a face corner of another shape, a count out of range, is not an error here:
 * the scan answers FALLBACK and the reference parser reads the file (and names the faulty line).
 *
 * Numbers: a float token is [+-]? (d+ [. d*] | . d+) ([eE] [+-]? d+)?; its value is correctly rounded:
 * Clinger's fast path (an exact mantissa m < 2^53 and a power 10^k, |k| <= 22, both exact in binary64,
 * one IEEE multiplication or division, which rounds once) and otherwise CPython's own correctly rounded
 * PyOS_string_to_double on the token (the same value as float(token)). Integers: [+-]? d{1,18}.
 *
 * Only the CPython C API and the buffer protocol; results are handed back as read-only buffers (Block) of
 * native float64 / int64 / uint8 values that numpy views without copying.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <float.h>

#define STATUS_INDENTED 1
#define STATUS_FALLBACK 2

/* ------------------------------------------------------------------------------------------------ */
/* growable arrays */
typedef struct {
    char *data;
    size_t len, cap; /* in bytes */
} Buf;

static int buf_reserve(Buf *b, size_t extra) {
    if (extra > SIZE_MAX - b->len) return -1; /* no size_t wrap: reported as out of memory */
    if (b->len + extra <= b->cap) return 0;
    size_t cap = b->cap ? b->cap : 4096;
    while (cap < b->len + extra) {
        if (cap > SIZE_MAX / 2) return -1;
        cap *= 2;
    }
    char *data = realloc(b->data, cap);
    if (!data) return -1;
    b->data = data;
    b->cap = cap;
    return 0;
}

#define PUSH(b, type, value)                                                                  \
    do {                                                                                       \
        if (buf_reserve(&(b), sizeof(type)) < 0) goto nomemory;                                \
        *(type *)((b).data + (b).len) = (value);                                               \
        (b).len += sizeof(type);                                                               \
    } while (0)

/* A Block owns a finished array's memory and lends it through the buffer protocol (read-only), so numpy
 * views the scan's results where they were written, without a copy. */
typedef struct {
    PyObject_HEAD
    char *data;
    Py_ssize_t len;
} Block;

static void block_dealloc(Block *self) {
    free(self->data);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int block_getbuffer(Block *self, Py_buffer *view, int flags) {
    return PyBuffer_FillInfo(view, (PyObject *)self, self->data ? self->data : (char *)"", self->len, 1, flags);
}

static PyBufferProcs block_as_buffer = {(getbufferproc)block_getbuffer, NULL};

static PyTypeObject BlockType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "bakekit._objparse.Block",
    .tp_basicsize = sizeof(Block),
    .tp_dealloc = (destructor)block_dealloc,
    .tp_as_buffer = &block_as_buffer,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The bytes of one array of a scan's result (read it with numpy.frombuffer).",
};

/* The Buf's memory as a Block (the Buf is emptied; its memory is freed when the Block is). */
static PyObject *buf_to_bytes(Buf *b) {
    Block *block = PyObject_New(Block, &BlockType);
    if (!block) {
        free(b->data);
        b->data = NULL;
        b->len = b->cap = 0;
        return NULL;
    }
    char *data = b->len && b->len < b->cap ? realloc(b->data, b->len) : b->data; /* give back the slack */
    block->data = data ? data : b->data;
    block->len = (Py_ssize_t)b->len;
    b->data = NULL;
    b->len = b->cap = 0;
    return (PyObject *)block;
}

/* ------------------------------------------------------------------------------------------------ */
/* numbers */
static const double POW10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                                 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

#define IS_DIGIT(c) ((unsigned char)((c) - '0') <= 9)

#if LDBL_MANT_DIG == 64
/* m 10^k (|k| <= 27) rounded to binary64 through one x87 extended operation: m < 2^64 and 10^k (5^27 <
 * 2^64) are exact in the 64-bit significand, so q = m 10^k (or m / 10^-k) is correctly rounded to 64
 * bits, |q - v| <= half an extended ulp; rounding q to 53 bits then gives v's correctly rounded double
 * unless q lies within one extended ulp of a midpoint between two doubles (its 11 extra bits 0x3FF,
 * 0x400 or 0x401). Returns 0 for those, and the caller asks CPython's exact conversion. The results here
 * (1e-27 .. 2e46) are normal doubles, so the 53-bit rounding point is the same for every one. */
static int extended_quotient(uint64_t mantissa, long exponent, double *out) {
    static const long double powers[28] = {
        1e0L,  1e1L,  1e2L,  1e3L,  1e4L,  1e5L,  1e6L,  1e7L,  1e8L,  1e9L,  1e10L, 1e11L, 1e12L, 1e13L,
        1e14L, 1e15L, 1e16L, 1e17L, 1e18L, 1e19L, 1e20L, 1e21L, 1e22L, 1e23L, 1e24L, 1e25L, 1e26L, 1e27L};
    volatile long double m = (long double)mantissa;
    volatile long double q = exponent < 0 ? m / powers[-exponent] : m * powers[exponent];
    long double qq = q;
    uint64_t bits;
    memcpy(&bits, &qq, sizeof(bits)); /* x87 layout: the 64-bit significand first (little-endian) */
    unsigned extra = (unsigned)(bits & 0x7FF);
    if (extra >= 0x3FF && extra <= 0x401) return 0;
    *out = (double)qq;
    return 1;
}
#endif

/* The float64 value of the token [q, e): 0 on success, -1 when it is not a plain decimal number (or
 * its value is not finite), -2 on a Python error (memory). */
static int parse_float(const unsigned char *q, const unsigned char *e, double *out) {
    const unsigned char *t = q;
    int negative = 0;
    if (t < e && (*t == '-' || *t == '+')) {
        negative = *t == '-';
        t++;
    }
    uint64_t mantissa = 0;
    int digits = 0, any = 0, truncated = 0;
    long exponent = 0;
    while (t < e && IS_DIGIT(*t)) {
        int d = *t - '0';
        any = 1;
        if (mantissa == 0 && d == 0) {
            /* a leading zero */
        } else if (digits < 19) {
            mantissa = mantissa * 10 + (uint64_t)d;
            digits++;
        } else {
            exponent++;
            truncated = 1;
        }
        t++;
    }
    if (t < e && *t == '.') {
        t++;
        while (t < e && IS_DIGIT(*t)) {
            int d = *t - '0';
            any = 1;
            if (mantissa == 0 && d == 0) {
                exponent--;
            } else if (digits < 19) {
                mantissa = mantissa * 10 + (uint64_t)d;
                digits++;
                exponent--;
            } else {
                truncated = 1;
            }
            t++;
        }
    }
    if (!any) return -1;
    if (t < e && (*t == 'e' || *t == 'E')) {
        t++;
        int exp_negative = 0;
        if (t < e && (*t == '-' || *t == '+')) {
            exp_negative = *t == '-';
            t++;
        }
        if (t == e || !IS_DIGIT(*t)) return -1;
        long power = 0;
        while (t < e && IS_DIGIT(*t)) {
            if (power < 100000) power = power * 10 + (*t - '0');
            t++;
        }
        exponent += exp_negative ? -power : power;
    }
    if (t != e) return -1;
    double value;
    if (mantissa == 0) {
        value = 0.0;
    } else if (!truncated && mantissa <= ((uint64_t)1 << 53) && exponent >= -22 && exponent <= 22) {
        value = exponent < 0 ? (double)mantissa / POW10[-exponent] : (double)mantissa * POW10[exponent];
#if LDBL_MANT_DIG == 64
    } else if (!truncated && exponent >= -27 && exponent <= 27 && extended_quotient(mantissa, exponent, &value)) {
        /* value set */
#endif
    } else {
        char small[128];
        size_t n = (size_t)(e - q);
        char *text = n < sizeof(small) ? small : malloc(n + 1);
        if (!text) {
            PyErr_NoMemory();
            return -2;
        }
        memcpy(text, q, n);
        text[n] = 0;
        char *stop = NULL;
        value = PyOS_string_to_double(text, &stop, NULL);
        int whole = stop == text + n;
        if (text != small) free(text);
        if (value == -1.0 && PyErr_Occurred()) {
            PyErr_Clear();
            return -1;
        }
        if (!whole) return -1;
        if (value != value || value - value != 0.0) return -1; /* NaN or inf: the reference decides */
        *out = value;
        return 0;
    }
    *out = negative ? -value : value;
    return 0;
}

/* The integer at *pq (advanced past it): 0 on success, -1 when there is none or it has over 18 digits. */
static int parse_int(const unsigned char **pq, const unsigned char *e, int64_t *out) {
    const unsigned char *t = *pq;
    int negative = 0;
    if (t < e && (*t == '-' || *t == '+')) {
        negative = *t == '-';
        t++;
    }
    const unsigned char *first = t;
    int64_t value = 0;
    while (t < e && IS_DIGIT(*t)) {
        if (t - first >= 18) return -1; /* a 19th digit: hand over, before it could overflow */
        value = value * 10 + (*t - '0');
        t++;
    }
    if (t == first) return -1;
    *out = negative ? -value : value;
    *pq = t;
    return 0;
}

#define IS_SEPARATOR(c) ((c) == ' ' || (c) == '\t')

/* ------------------------------------------------------------------------------------------------ */
/* OBJ */
enum { KIND_OTHER, KIND_V, KIND_VT, KIND_VN, KIND_F, KIND_NAME };

typedef struct {
    Buf values; /* double */
    Buf counts; /* uint8: numbers on each line */
    Buf lines;  /* int64: line index */
} Rows;

/* Parse the numbers of one v/vt/vn line [q, le) into rows: 0, -1 (fallback) or -2 (Python error). */
static int float_line(const unsigned char *q, const unsigned char *le, Rows *rows, int lo, int hi,
                      int64_t line) {
    if (buf_reserve(&rows->values, (size_t)hi * sizeof(double)) < 0) goto nomemory;
    double *values = (double *)(rows->values.data + rows->values.len);
    int count = 0;
    for (;;) {
        while (q < le && IS_SEPARATOR(*q)) q++;
        if (q == le) break;
        const unsigned char *t = q;
        while (t < le && *t > ' ') t++;
        if (t == q) return -1; /* a control byte */
        if (count == hi) return -1;
        int status = parse_float(q, t, &values[count]);
        if (status) return status;
        count++;
        q = t;
    }
    if (count < lo) return -1;
    rows->values.len += (size_t)count * sizeof(double);
    PUSH(rows->counts, uint8_t, (uint8_t)count);
    PUSH(rows->lines, int64_t, line);
    return 0;
nomemory:
    PyErr_NoMemory();
    return -2;
}

typedef struct {
    Buf lines;     /* int64 */
    Buf counts;    /* int64: corners of each face */
    Buf codes;     /* uint8: 0 v, 1 v/vt, 2 v/vt/vn, 3 v//vn */
    Buf column[3]; /* int64: every corner's 0-based v, vt, vn index (zero where the corner has none) */
    int64_t largest[3];
} Faces;

/* A face index made 0-based: 1-based, or negative counting back from the ``seen`` lines read so far;
 * 0 on success, -1 for 0 or a negative index reaching before the first line (the reference names it). */
static inline int resolve_index(int64_t index, int64_t seen, int64_t *out) {
    if (index > 0) *out = index - 1;
    else if (index < 0 && seen + index >= 0) *out = seen + index;
    else return -1;
    return 0;
}

static int face_line(const unsigned char *q, const unsigned char *le, Faces *faces, const int64_t seen[3],
                     int64_t line) {
    int64_t count = 0;
    int form = -1;
    for (;;) {
        while (q < le && IS_SEPARATOR(*q)) q++;
        if (q == le) break;
        int64_t index[3] = {0, 0, 0}, resolved[3] = {0, 0, 0};
        int code = 0;
        if (parse_int(&q, le, &index[0])) return -1;
        if (q < le && *q == '/') {
            q++;
            if (q < le && *q == '/') {
                q++;
                if (parse_int(&q, le, &index[2])) return -1;
                code = 3;
            } else {
                if (parse_int(&q, le, &index[1])) return -1;
                code = 1;
                if (q < le && *q == '/') {
                    q++;
                    if (parse_int(&q, le, &index[2])) return -1;
                    code = 2;
                }
            }
        }
        if (q < le && !IS_SEPARATOR(*q)) return -1;
        if (form < 0) form = code;
        else if (code != form) return -1;
        const int present[3] = {1, code == 1 || code == 2, code == 2 || code == 3};
        for (int k = 0; k < 3; k++) {
            if (!present[k]) continue;
            if (resolve_index(index[k], seen[k], &resolved[k])) return -1;
            if (resolved[k] > faces->largest[k]) faces->largest[k] = resolved[k];
        }
        for (int k = 0; k < 3; k++) PUSH(faces->column[k], int64_t, resolved[k]);
        count++;
    }
    if (count < 3) return -1;
    PUSH(faces->lines, int64_t, line);
    PUSH(faces->counts, int64_t, count);
    PUSH(faces->codes, uint8_t, (uint8_t)form);
    return 0;
nomemory:
    PyErr_NoMemory();
    return -2;
}

static void free_faces(Faces *f) {
    free(f->lines.data);
    free(f->counts.data);
    free(f->codes.data);
    for (int k = 0; k < 3; k++) free(f->column[k].data);
}

static void free_rows(Rows *r) {
    free(r->values.data);
    free(r->counts.data);
    free(r->lines.data);
}

PyDoc_STRVAR(scan_obj_doc,
"scan_obj(buffer) -> int | tuple\n\n"
"One pass over an OBJ file's bytes (CR-free, backslash continuations joined, ending with a newline).\n"
"Returns 1 when a line is indented (the caller strips the lines and scans again), 2 when the reference\n"
"parser must read the file, or a tuple of read-only buffers: for v, vt and vn each (values float64, numbers\n"
"per line uint8, line indices int64); then faces (line indices int64, corners per face int64, corner\n"
"form per face uint8, and the 0-based v, vt, vn index of every corner (int64 each, zero where absent;\n"
"negative ones resolved, all in range)), then o/g lines (line indices, starts, ends; int64).");

static PyObject *scan_obj(PyObject *self, PyObject *arg) {
    Py_buffer view;
    if (PyObject_GetBuffer(arg, &view, PyBUF_SIMPLE) < 0) return NULL;
    const unsigned char *s = view.buf, *end = s + view.len;
    Rows rows[3];
    Faces faces;
    Buf name_lines = {0}, name_starts = {0}, name_ends = {0};
    memset(rows, 0, sizeof(rows));
    memset(&faces, 0, sizeof(faces));
    faces.largest[0] = faces.largest[1] = faces.largest[2] = -1; /* no corner has the field yet */
    int status = 0;
    if (view.len == 0 || end[-1] != '\n') status = STATUS_FALLBACK;
    const unsigned char *p = s;
    int64_t line = 0, seen[3] = {0, 0, 0}; /* v, vt, vn lines read so far */
    while (!status && p < end) {
        const unsigned char *le = memchr(p, '\n', (size_t)(end - p));
        Py_ssize_t n = le - p;
        unsigned char c0 = n > 0 ? p[0] : '\n', c1 = n > 1 ? p[1] : '\n', c2 = n > 2 ? p[2] : '\n';
#define BLANK(c) ((c) == ' ' || (c) == '\t' || (c) == '\n')
        int kind = KIND_OTHER;
        if ((c0 == ' ' || c0 == '\t') && n > 1) {
            status = STATUS_INDENTED;
            break;
        }
        if (c0 == 'v') {
            if (BLANK(c1)) kind = KIND_V;
            else if (c1 == 't' && BLANK(c2)) kind = KIND_VT;
            else if (c1 == 'n' && BLANK(c2)) kind = KIND_VN;
        } else if (c0 == 'f' && BLANK(c1)) {
            kind = KIND_F;
        } else if ((c0 == 'o' || c0 == 'g') && BLANK(c1)) {
            kind = KIND_NAME;
        }
#undef BLANK
        int result = 0;
        switch (kind) {
        case KIND_V: result = float_line(p + 1, le, &rows[0], 3, 7, line); seen[0]++; break;
        case KIND_VT: result = float_line(p + 2, le, &rows[1], 1, 3, line); seen[1]++; break;
        case KIND_VN: result = float_line(p + 2, le, &rows[2], 3, 3, line); seen[2]++; break;
        case KIND_F: result = face_line(p + 1, le, &faces, seen, line); break;
        case KIND_NAME:
            PUSH(name_lines, int64_t, line);
            PUSH(name_starts, int64_t, (int64_t)(p - s));
            PUSH(name_ends, int64_t, (int64_t)(le - s));
            break;
        default: break;
        }
        if (result == -2) goto error;
        if (result == -1) status = STATUS_FALLBACK;
        p = le + 1;
        line++;
    }
    PyBuffer_Release(&view);
    for (int k = 0; k < 3 && !status; k++)  /* an index beyond the last line: the reference names it */
        if (faces.largest[k] >= seen[k]) status = STATUS_FALLBACK;
    if (status) {
        for (int i = 0; i < 3; i++) free_rows(&rows[i]);
        free_faces(&faces);
        free(name_lines.data);
        free(name_starts.data);
        free(name_ends.data);
        return PyLong_FromLong(status);
    }
    {
        Buf *all[] = {&rows[0].values, &rows[0].counts, &rows[0].lines, &rows[1].values, &rows[1].counts,
                      &rows[1].lines, &rows[2].values, &rows[2].counts, &rows[2].lines, &faces.lines,
                      &faces.counts, &faces.codes, &faces.column[0], &faces.column[1], &faces.column[2], &name_lines, &name_starts, &name_ends};
        const int n = (int)(sizeof(all) / sizeof(all[0]));
        PyObject *out = PyTuple_New(n);
        if (!out) {
            for (int i = 0; i < n; i++) free(all[i]->data);
            return NULL;
        }
        int failed = 0;
        for (int i = 0; i < n; i++) {
            PyObject *item = failed ? NULL : buf_to_bytes(all[i]);
            if (!item) {
                failed = 1;
                free(all[i]->data);
                all[i]->data = NULL;
                continue;
            }
            PyTuple_SET_ITEM(out, i, item);
        }
        if (failed) {
            Py_DECREF(out);
            return NULL;
        }
        return out;
    }
nomemory:
    PyErr_NoMemory();
error:
    PyBuffer_Release(&view);
    for (int i = 0; i < 3; i++) free_rows(&rows[i]);
    free_faces(&faces);
    free(name_lines.data);
    free(name_starts.data);
    free(name_ends.data);
    return NULL;
}

/* ------------------------------------------------------------------------------------------------ */
/* whitespace-separated numbers, line by line (an ASCII PLY element) */
PyDoc_STRVAR(scan_numbers_doc,
"scan_numbers(buffer) -> tuple | None\n\n"
"Every number of the newline-separated lines of buffer (a final line without a newline counts):\n"
"(values float64, numbers per line int64) as read-only buffers, or None when a token is not a plain\n"
"decimal number or a byte other than space, tab, CR and LF separates them (the caller's reference\n"
"parser then reads the block).");

static PyObject *scan_numbers(PyObject *self, PyObject *arg) {
    Py_buffer view;
    if (PyObject_GetBuffer(arg, &view, PyBUF_SIMPLE) < 0) return NULL;
    const unsigned char *q = view.buf, *end = q + view.len;
    Buf values = {0}, counts = {0};
    int fallback = 0;
    int64_t count = 0;
    int pending = 0; /* a line has begun */
    while (q < end) {
        unsigned char c = *q;
        if (c == '\n') {
            PUSH(counts, int64_t, count);
            count = 0;
            pending = 0;
            q++;
            continue;
        }
        pending = 1;
        if (c == ' ' || c == '\t' || c == '\r') {
            q++;
            continue;
        }
        if (c < ' ') {
            fallback = 1;
            break;
        }
        const unsigned char *t = q;
        while (t < end && *t > ' ') t++;
        double value;
        int status = parse_float(q, t, &value);
        if (status == -2) goto error;
        if (status) {
            fallback = 1;
            break;
        }
        PUSH(values, double, value);
        count++;
        q = t;
    }
    if (!fallback && pending) PUSH(counts, int64_t, count);
    PyBuffer_Release(&view);
    if (fallback) {
        free(values.data);
        free(counts.data);
        Py_RETURN_NONE;
    }
    {
        PyObject *a = buf_to_bytes(&values);
        PyObject *b = a ? buf_to_bytes(&counts) : NULL;
        if (!a || !b) {
            Py_XDECREF(a);
            free(counts.data);
            return NULL;
        }
        return Py_BuildValue("(NN)", a, b);
    }
nomemory:
    PyErr_NoMemory();
error:
    PyBuffer_Release(&view);
    free(values.data);
    free(counts.data);
    return NULL;
}

/* ------------------------------------------------------------------------------------------------ */
/* binary PLY records with list properties */
PyDoc_STRVAR(ply_records_doc,
"ply_records(buffer, offset, count, layout, big_endian) -> tuple | None\n\n"
"Walk count binary PLY records from offset. layout: one (count type, width) per property: count type\n"
"'' for a scalar of width bytes, else one of 'bBhHiI' (the list length's type) with width the item size.\n"
"Returns (0, end offset, record offsets int64 (count,), list lengths int64 (count, lists)), or\n"
"(1, record) when the data ends inside that record, or (2, record, property, length) for a negative list\n"
"length; None for a layout it does not read (the caller's own reader then walks the records).");

static PyObject *ply_records(PyObject *self, PyObject *args) {
    Py_buffer view;
    Py_ssize_t offset, count;
    PyObject *layout;
    int big_endian;
    if (!PyArg_ParseTuple(args, "y*nnOp", &view, &offset, &count, &layout, &big_endian)) return NULL;
    PyObject *result = NULL;
    Py_ssize_t n_props = PySequence_Size(layout);
    int kinds[64], widths[64], n_lists = 0;
    if (n_props < 0 || n_props > 64 || offset < 0 || count < 0) {
        PyBuffer_Release(&view);
        if (n_props < 0) return NULL;
        Py_RETURN_NONE;
    }
    for (Py_ssize_t i = 0; i < n_props; i++) {
        PyObject *item = PySequence_GetItem(layout, i);
        const char *kind;
        int width;
        if (!item || !PyArg_ParseTuple(item, "si", &kind, &width)) {
            Py_XDECREF(item);
            PyBuffer_Release(&view);
            return NULL;
        }
        if (width <= 0 || width > 8 || strlen(kind) > 1 || (kind[0] && !strchr("bBhHiI", kind[0]))) {
            Py_DECREF(item);
            PyBuffer_Release(&view);
            Py_RETURN_NONE;
        }
        kinds[i] = kind[0];
        Py_DECREF(item); /* kind points into item's string: used up to here */
        widths[i] = width;
        n_lists += kind[0] != 0;
    }
    const unsigned char *data = view.buf;
    const Py_ssize_t size = view.len;
    Buf offsets = {0}, lengths = {0};
    if (n_lists > 0 && count > size - offset) { /* each record holds at least one list length byte */
        PyBuffer_Release(&view);
        return Py_BuildValue("(in)", 1, size > offset ? size - offset : 0);
    }
    if (buf_reserve(&offsets, (size_t)count * sizeof(int64_t)) < 0 ||
        buf_reserve(&lengths, (size_t)count * (size_t)n_lists * sizeof(int64_t)) < 0)
        goto nomemory;
    int64_t *record_offsets = (int64_t *)offsets.data, *list_lengths = (int64_t *)lengths.data;
    Py_ssize_t position = offset;
    for (Py_ssize_t r = 0; r < count; r++) {
        record_offsets[r] = position;
        int list = 0;
        for (Py_ssize_t i = 0; i < n_props; i++) {
            if (!kinds[i]) {
                position += widths[i];
                continue;
            }
            int cw = kinds[i] == 'b' || kinds[i] == 'B' ? 1 : kinds[i] == 'h' || kinds[i] == 'H' ? 2 : 4;
            if (position + cw > size) {
                result = Py_BuildValue("(in)", 1, r);
                goto done;
            }
            unsigned char b[4];
            for (int j = 0; j < cw; j++) b[j] = data[position + (big_endian ? cw - 1 - j : j)];
            int64_t k;
            switch (kinds[i]) {
            case 'b': k = (int8_t)b[0]; break;
            case 'B': k = b[0]; break;
            case 'h': k = (int16_t)(b[0] | b[1] << 8); break;
            case 'H': k = (uint16_t)(b[0] | b[1] << 8); break;
            case 'i': k = (int32_t)((uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24); break;
            default: k = (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24; break;
            }
            if (k < 0) {
                result = Py_BuildValue("(innL)", 2, r, i, (long long)k);
                goto done;
            }
            list_lengths[r * n_lists + list++] = k;
            position += cw + (Py_ssize_t)k * widths[i];
            if (position > size) break; /* reported below, as the record's end past the data */
        }
        if (position > size) {
            result = Py_BuildValue("(in)", 1, r);
            goto done;
        }
    }
    offsets.len = (size_t)count * sizeof(int64_t);
    lengths.len = (size_t)count * (size_t)n_lists * sizeof(int64_t);
    {
        PyObject *a = buf_to_bytes(&offsets);
        PyObject *b = a ? buf_to_bytes(&lengths) : NULL;
        if (!a || !b) {
            Py_XDECREF(a);
            free(lengths.data);
            PyBuffer_Release(&view);
            return NULL;
        }
        result = Py_BuildValue("(inNN)", 0, position, a, b);
    }
done:
    free(offsets.data);
    free(lengths.data);
    PyBuffer_Release(&view);
    return result;
nomemory:
    free(offsets.data);
    free(lengths.data);
    PyBuffer_Release(&view);
    return PyErr_NoMemory();
}

/* ------------------------------------------------------------------------------------------------ */
static PyMethodDef methods[] = {
    {"scan_obj", scan_obj, METH_O, scan_obj_doc},
    {"scan_numbers", scan_numbers, METH_O, scan_numbers_doc},
    {"ply_records", ply_records, METH_VARARGS, ply_records_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "bakekit._objparse",
    "The byte scan behind bakekit's OBJ and ASCII PLY readers (see bakekit/io/obj.py).", -1, methods,
};

PyMODINIT_FUNC PyInit__objparse(void) {
    if (PyType_Ready(&BlockType) < 0) return NULL;
    return PyModule_Create(&module);
}
