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
 * one IEEE multiplication or division, which rounds once), an x87 extended-precision product checked
 * against the midpoints, and otherwise the C library's correctly rounded strtod_l in the C locale (glibc's
 * is exact, as CPython's float(token) is: both give the nearest double, ties to even). Integers:
 * [+-]? d{1,18}.
 *
 * scan_obj runs without the GIL and, on a large file, on several threads: the bytes are cut into chunks
 * at line ends, each chunk is scanned on its own (line numbers and v/vt/vn counts local to it, a negative
 * face index kept relative to the chunk's own count) and the chunks are joined in file order, so the
 * result is the same whatever the thread count.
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
#include <locale.h>
#include <pthread.h>
#include <sys/mman.h>
#include <errno.h>
#include <unistd.h>

#define STATUS_INDENTED 1
#define STATUS_FALLBACK 2
#define STATUS_NOT_PLAIN 3 /* scan_obj_fd: CR or a backslash continuation (normalise, then scan_obj) */
#define STATUS_CHANGED 4   /* scan_obj_fd: the file is shorter than its size said, or a read failed */

/* ------------------------------------------------------------------------------------------------ */
/* growable arrays */
typedef struct {
    char *data;
    size_t len, cap; /* in bytes */
} Buf;

#define HUGE_PAGE ((uintptr_t)2 << 20)
#define HUGE_BUF_BYTES ((size_t)8 << 20)

/* Room for extra more bytes (capacity doubling); 0, or -1 when memory ran out. A large array (the values
 * and indices of a big file: ~70 MB for 500k triangles) is advised to use transparent huge pages, where
 * the system has them in "madvise" mode, as numpy does for its own large arrays: its first touch of fresh
 * memory was about a third of the scan's time in 4 kB page faults. */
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
#ifdef MADV_HUGEPAGE
    if (cap >= HUGE_BUF_BYTES) { /* transparent huge pages: one fault per 2 MB instead of one per 4 kB */
        uintptr_t first = ((uintptr_t)data + HUGE_PAGE - 1) & ~(uintptr_t)(HUGE_PAGE - 1);
        uintptr_t last = ((uintptr_t)data + cap) & ~(uintptr_t)(HUGE_PAGE - 1);
        if (last > first) madvise((void *)first, last - first, MADV_HUGEPAGE); /* advice: failure is harmless */
    }
#endif
    return 0;
}

#define PUSH(b, type, value)                                                                  \
    do {                                                                                       \
        if ((b).cap - (b).len < sizeof(type) && buf_reserve(&(b), sizeof(type)) < 0) goto nomemory; \
        *(type *)((b).data + (b).len) = (value);                                               \
        (b).len += sizeof(type);                                                               \
    } while (0)

/* A Block owns a finished array's memory and lends it through the buffer protocol, writable (nothing else
 * holds it), so numpy views the scan's results where they were written, without a copy, and the mesh's
 * arrays made from them are its own. */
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
    return PyBuffer_FillInfo(view, (PyObject *)self, self->data ? self->data : (char *)"", self->len, 0, flags);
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
    if (!b->len) { /* room reserved and never used */
        free(b->data);
        data = b->data = NULL;
    }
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

/* Digits eight at a time, in one little-endian 64-bit word v of the bytes at t (byte i is t[i]).
 * digit_count8: how many of them, from the first, are ASCII digits (0..8): a byte is one when its high
 * nibble is 3 and still 3 after adding 6 (0x30..0x39); adding 6 carries only out of a non-digit byte, so
 * the lowest flagged byte is the first non-digit. digits_value: the value of the first n (1..8) as a
 * decimal number: shifted up so they end the word (the bytes below become zeros, leading zeros of the
 * number), then three multiply-shift steps combine neighbours in pairs (d0 * 10 + d1), quads (* 100) and
 * the whole (* 10^4), each product's carries staying inside its lane. */
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__ && defined(__GNUC__)
#define WORD_DIGITS 1
static inline int digit_count8(uint64_t v) {
    uint64_t flagged = ((v & 0xF0F0F0F0F0F0F0F0ULL) ^ 0x3030303030303030ULL) |
                       (((v + 0x0606060606060606ULL) & 0xF0F0F0F0F0F0F0F0ULL) ^ 0x3030303030303030ULL);
    return flagged ? __builtin_ctzll(flagged) >> 3 : 8;
}

static inline uint64_t digits_value(uint64_t v, int n) {
    v <<= 8 * (8 - n);
    v = ((v & 0x0F0F0F0F0F0F0F0FULL) * (10 * 256 + 1)) >> 8;
    v = ((v & 0x00FF00FF00FF00FFULL) * (100 * 65536 + 1)) >> 16;
    return (uint32_t)(((v & 0x0000FFFF0000FFFFULL) * (10000ULL * ((uint64_t)1 << 32) + 1)) >> 32);
}
#else
#define WORD_DIGITS 0
#endif

/* Clinger's fast path needs double arithmetic rounded once, in double (not x87's extended registers on
 * 32-bit x86: FLT_EVAL_METHOD 2 would round twice). The extended-precision path reads the x87 80-bit
 * layout (little-endian, the significand first): x86 only. Elsewhere those tokens take strtod_l. */
#if !defined(FLT_EVAL_METHOD) || FLT_EVAL_METHOD == 0
#define CLINGER 1
#else
#define CLINGER 0
#endif
#if LDBL_MANT_DIG == 64 && (defined(__x86_64__) || defined(__i386__))
#define X87_EXTENDED 1
#else
#define X87_EXTENDED 0
#endif

static const uint64_t POW10_INT[9] = {1, 10, 100, 1000, 10000, 100000, 1000000, 10000000, 100000000};

/* The significant digits of one digit run at t (not beyond e; the word reads stay before limit, the end
 * of the buffer) folded into *mantissa (at most 19 digits; the rest only move the exponent (integer
 * part) or are dropped (fraction), and set *truncated). Leading zeros are not significant: in a fraction
 * each moves the exponent. Returns the first byte after the run. */
static inline const unsigned char *digit_run(const unsigned char *t, const unsigned char *e,
                                             const unsigned char *limit, int fraction, uint64_t *mantissa,
                                             int *digits, long *exponent, int *any, int *truncated) {
    while (*mantissa == 0 && t < e && *t == '0') {
        *any = 1;
        if (fraction) (*exponent)--;
        t++;
    }
#if WORD_DIGITS
    while (limit - t >= 8) {
        uint64_t v;
        memcpy(&v, t, 8);
        int n = digit_count8(v);
        if (n > e - t) n = (int)(e - t);
        if (n == 0) return t;
        if (*digits + n > 19) break; /* the byte loop below counts what is kept */
        *mantissa = *mantissa * POW10_INT[n] + digits_value(v, n);
        *digits += n;
        *any = 1;
        if (fraction) *exponent -= n;
        t += n;
        if (n < 8) return t;
    }
#else
    (void)limit;
#endif
    while (t < e && IS_DIGIT(*t)) {
        int d = *t - '0';
        *any = 1;
        if (*mantissa == 0 && d == 0) {
            if (fraction) (*exponent)--; /* a leading zero */
        } else if (*digits < 19) {
            *mantissa = *mantissa * 10 + (uint64_t)d;
            (*digits)++;
            if (fraction) (*exponent)--;
        } else {
            if (!fraction) (*exponent)++;
            *truncated = 1;
        }
        t++;
    }
    return t;
}

#if X87_EXTENDED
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

/* The C locale, for strtod_l: the decimal point is '.' whatever locale the process has set. */
static locale_t c_numeric;

/* The float64 value of the number at q (it ends before e; the word reads stay before limit): 0 with *stop
 * the byte after it, -1 when there is no plain decimal number there (or its value is not finite), -2 when
 * memory ran out. No Python API (scan threads run without the GIL). */
static int parse_number(const unsigned char *q, const unsigned char *e, const unsigned char *limit,
                        double *out, const unsigned char **stop) {
    const unsigned char *t = q;
    int negative = 0;
    if (t < e && (*t == '-' || *t == '+')) {
        negative = *t == '-';
        t++;
    }
    uint64_t mantissa = 0;
    int digits = 0, any = 0, truncated = 0;
    long exponent = 0;
    t = digit_run(t, e, limit, 0, &mantissa, &digits, &exponent, &any, &truncated);
    if (t < e && *t == '.') {
        t++;
        t = digit_run(t, e, limit, 1, &mantissa, &digits, &exponent, &any, &truncated);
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
            else truncated = 1; /* capped: only the exact conversion below may judge the value */
            t++;
        }
        exponent += exp_negative ? -power : power;
    }
    *stop = t;
    e = t; /* the token, for the exact conversion below */
    double value;
    if (mantissa == 0) {
        value = 0.0;
    } else if (CLINGER && !truncated && mantissa <= ((uint64_t)1 << 53) && exponent >= -22 && exponent <= 22) {
        value = exponent < 0 ? (double)mantissa / POW10[-exponent] : (double)mantissa * POW10[exponent];
#if X87_EXTENDED
    } else if (!truncated && exponent >= -27 && exponent <= 27 && extended_quotient(mantissa, exponent, &value)) {
        /* value set */
#endif
    } else {
        char small[128];
        size_t n = (size_t)(e - q);
        char *text = n < sizeof(small) ? small : malloc(n + 1);
        if (!text) return -2;
        memcpy(text, q, n);
        text[n] = 0;
        char *stop = NULL;
        value = strtod_l(text, &stop, c_numeric);
        int whole = stop == text + n;
        if (text != small) free(text);
        if (!whole) return -1;
        if (value != value || value - value != 0.0) return -1; /* NaN or inf: the reference decides */
        *out = value;
        return 0;
    }
    *out = negative ? -value : value;
    return 0;
}

/* The float64 value of the whole token [q, e): parse_number's answers, -1 also when the number ends
 * before the token does. */
static int parse_float(const unsigned char *q, const unsigned char *e, const unsigned char *limit, double *out) {
    const unsigned char *stop = q;
    int status = parse_number(q, e, limit, out, &stop);
    return status ? status : stop == e ? 0 : -1;
}

/* The integer at *pq (advanced past it; not beyond e, word reads before limit): 0 on success, -1 when
 * there is none or it has over 18 digits. */
static int parse_int(const unsigned char **pq, const unsigned char *e, const unsigned char *limit, int64_t *out) {
    const unsigned char *t = *pq;
    int negative = 0;
    if (t < e && (*t == '-' || *t == '+')) {
        negative = *t == '-';
        t++;
    }
    const unsigned char *first = t;
    int64_t value = 0;
#if WORD_DIGITS
    if (limit - t >= 8) { /* the usual index, under 8 digits: one word */
        uint64_t v;
        memcpy(&v, t, 8);
        int n = digit_count8(v);
        if (n > e - t) n = (int)(e - t);
        if (n == 0) return -1;
        if (n < 8) {
            value = (int64_t)digits_value(v, n);
            t += n;
            goto done;
        }
    }
#else
    (void)limit;
#endif
    while (t < e && IS_DIGIT(*t)) {
        if (t - first >= 18) return -1; /* a 19th digit: hand over, before it could overflow */
        value = value * 10 + (*t - '0');
        t++;
    }
    if (t == first) return -1;
#if WORD_DIGITS
done:
#endif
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

/* Parse the numbers of one v/vt/vn line [q, le) into rows (word reads before limit, the buffer's end): 0,
 * -1 (fallback) or -2 (out of memory). */
static int float_line(const unsigned char *q, const unsigned char *le, const unsigned char *limit, Rows *rows,
                      int lo, int hi, int64_t line) {
    if (buf_reserve(&rows->values, (size_t)hi * sizeof(double)) < 0) goto nomemory;
    double *values = (double *)(rows->values.data + rows->values.len);
    int count = 0;
    for (;;) {
        while (q < le && IS_SEPARATOR(*q)) q++;
        if (q == le) break;
        if (count == hi) return -1;
        const unsigned char *stop = q;
        int status = parse_number(q, le, limit, &values[count], &stop); /* -1 on a control byte too */
        if (status) return status;
        if (stop < le && !IS_SEPARATOR(*stop)) return -1; /* the token goes on: not a plain number */
        count++;
        q = stop;
    }
    if (count < lo) return -1;
    rows->values.len += (size_t)count * sizeof(double);
    PUSH(rows->counts, uint8_t, (uint8_t)count);
    PUSH(rows->lines, int64_t, line);
    return 0;
nomemory:
    return -2;
}

typedef struct {
    Buf lines;     /* int64 */
    Buf counts;    /* int64: corners of each face */
    Buf codes;     /* uint8: 0 v, 1 v/vt, 2 v/vt/vn, 3 v//vn */
    Buf column[3]; /* int64: every corner's 0-based v, vt, vn index (zero where the corner has none) */
    int64_t largest[3];  /* the largest positive (1-based) index resolved, -1 for none */
    int negative[3];     /* some corner's index is negative (tagged: see resolve_index) */
    int lazy[3];         /* vt and vn: LAZY_* (below); v's column is always stored */
} Faces;

/* The vt and vn columns are stored only once they say something v's does not: while every corner so far
 * has the field with the same positive index as v (one index space, `f 7/7/7`: bakekit's own OBJs and many
 * exporters') or has no such field at all, the column is not written (for 517k triangles, 25 MB of fresh
 * memory and its page faults saved, and the join's largest copies). The first corner that differs writes
 * the column out (a copy of v's so far, or zeros) and stores from then on. */
enum { LAZY_STORED = 0, LAZY_EMPTY, LAZY_SAME, LAZY_ABSENT };

/* Column k of f stored out: `corners` entries, each v's (LAZY_SAME) or zero (LAZY_ABSENT). 0 or -2. */
static int store_column(Faces *f, int k, size_t corners) {
    Buf *b = &f->column[k];
    if (f->lazy[k] == LAZY_SAME || f->lazy[k] == LAZY_ABSENT) {
        if (buf_reserve(b, corners * sizeof(int64_t)) < 0) return -2;
        if (f->lazy[k] == LAZY_SAME) memcpy(b->data, f->column[0].data, corners * sizeof(int64_t));
        else memset(b->data, 0, corners * sizeof(int64_t));
        b->len = corners * sizeof(int64_t);
    }
    f->lazy[k] = LAZY_STORED;
    return 0;
}

/* A negative face index counts back from the v/vt/vn lines read so far, which a chunk knows only from its
 * own start: it is stored as (chunk-local count + index) + NEGATIVE_TAG (a value below -2^61, since
 * |index| < 10^18 < 2^60), and made absolute when the chunks are joined (join_chunks). */
#define NEGATIVE_TAG (-((int64_t)1 << 62))

/* A face index made 0-based: 1-based, or negative (tagged, above); 0 on success, -1 for 0 (the reference
 * names it). */
static inline int resolve_index(int64_t index, int64_t seen, int64_t *out) {
    if (index > 0) *out = index - 1;
    else if (index < 0) *out = seen + index + NEGATIVE_TAG;
    else return -1;
    return 0;
}

static int face_line(const unsigned char *q, const unsigned char *le, const unsigned char *limit, Faces *faces,
                     const int64_t seen[3], int64_t line) {
    int64_t count = 0;
    int form = -1;
    for (;;) {
        while (q < le && IS_SEPARATOR(*q)) q++;
        if (q == le) break;
        int64_t index[3] = {0, 0, 0}, resolved[3] = {0, 0, 0};
        int code = 0;
        if (parse_int(&q, le, limit, &index[0])) return -1;
        if (q < le && *q == '/') {
            q++;
            if (q < le && *q == '/') {
                q++;
                if (parse_int(&q, le, limit, &index[2])) return -1;
                code = 3;
            } else {
                if (parse_int(&q, le, limit, &index[1])) return -1;
                code = 1;
                if (q < le && *q == '/') {
                    q++;
                    if (parse_int(&q, le, limit, &index[2])) return -1;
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
            if (index[k] < 0) faces->negative[k] = 1;
            else if (resolved[k] > faces->largest[k]) faces->largest[k] = resolved[k];
        }
        PUSH(faces->column[0], int64_t, resolved[0]);
        for (int k = 1; k < 3; k++) {
            int lazy = faces->lazy[k];
            if (lazy != LAZY_STORED) {
                int same = present[k] && index[k] > 0 && index[0] > 0 && resolved[k] == resolved[0];
                if (lazy == LAZY_EMPTY && (same || !present[k])) {
                    faces->lazy[k] = same ? LAZY_SAME : LAZY_ABSENT;
                    continue;
                }
                if ((lazy == LAZY_SAME && same) || (lazy == LAZY_ABSENT && !present[k])) continue;
                size_t before = faces->column[0].len / sizeof(int64_t) - 1; /* the corners before this one */
                if (store_column(faces, k, lazy == LAZY_EMPTY ? 0 : before) < 0) goto nomemory;
            }
            PUSH(faces->column[k], int64_t, resolved[k]);
        }
        count++;
    }
    if (count < 3) return -1;
    PUSH(faces->lines, int64_t, line);
    PUSH(faces->counts, int64_t, count);
    PUSH(faces->codes, uint8_t, (uint8_t)form);
    return 0;
nomemory:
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

/* One chunk of an OBJ file's lines and what its scan found: line indices and v/vt/vn counts local to it. */
typedef struct {
    const unsigned char *begin, *end, *file, *limit; /* the chunk [begin, end), whole lines; the file's bytes
                                                        [file, limit) */
    Rows rows[3];
    Faces faces;
    Buf name_lines, name_starts, name_ends; /* starts and ends: offsets in the file (or in names) */
    Buf names;                              /* a file scanned as it is read: the o/g lines' bytes */
    int64_t lines, seen[3];                 /* lines, and v, vt, vn lines, in this chunk */
    int status;                             /* 0, STATUS_INDENTED, STATUS_FALLBACK, STATUS_NOT_PLAIN, STATUS_CHANGED,
                                               or -2: out of memory */
    /* a file scanned as it is read (scan_obj_fd): the chunk's lines are those starting in (first line end at
     * or past from, ..., to] (from 0: from the start), read `piece` bytes at a time through one buffer */
    int fd;
    size_t from, to, size, piece;
    int *stop; /* set by the first chunk with a finding: the others stop reading (the caller reads it whole) */
} Chunk;

static void free_chunk(Chunk *c) {
    for (int i = 0; i < 3; i++) free_rows(&c->rows[i]);
    free_faces(&c->faces);
    free(c->name_lines.data);
    free(c->name_starts.data);
    free(c->name_ends.data);
    free(c->names.data);
}

/* A chunk's state before its first line; `text`: its bytes (or about), for the arrays' first room. */
static void chunk_start(Chunk *c, size_t text) {
    c->faces.largest[0] = c->faces.largest[1] = c->faces.largest[2] = -1; /* no corner has the field yet */
    c->faces.lazy[0] = LAZY_STORED;
    c->faces.lazy[1] = c->faces.lazy[2] = LAZY_EMPTY;
    /* The large arrays (the v, vt and vn values and v's face column; vt's and vn's are written only if
     * they differ from v's) get room for a typical file at once, a quarter of the chunk's text in bytes
     * each (rounded up to a power of two; a value or index takes 8 bytes and 4-20 of text: 517k triangles
     * in 74 MB hold 6 MB of v values, 12 MB per face column): address space only, its pages come as they are
     * written, in huge pages where the system allows (one fault per 2 MB, not per 4 kB: a third of the
     * scan's time went to page faults while the arrays grew). Where that room cannot be had, or falls
     * short, the arrays grow as usual. */
    if (text >= HUGE_BUF_BYTES) {
        for (int k = 0; k < 3; k++) (void)buf_reserve(&c->rows[k].values, text / 4);
        (void)buf_reserve(&c->faces.column[0], text / 4); /* vt's and vn's when they are stored (lazy) */
    }
}

/* Scan the whole lines [p, end) into the chunk, after its c->lines lines so far (no Python API: runs without
 * the GIL); word reads stay before limit. An o/g line's offsets are p - name_base, or, with `copy_names`,
 * its bytes are copied to c->names and the offsets are there. The first finding that ends the chunk is
 * its status (returns it too). */
static int scan_lines(Chunk *c, const unsigned char *p, const unsigned char *end, const unsigned char *limit,
                      const unsigned char *name_base, int copy_names) {
    int64_t line = c->lines;
    while (p < end) {
        const unsigned char *le = memchr(p, '\n', (size_t)(end - p));
        Py_ssize_t n = le - p;
        unsigned char c0 = n > 0 ? p[0] : '\n', c1 = n > 1 ? p[1] : '\n', c2 = n > 2 ? p[2] : '\n';
#define BLANK(c) ((c) == ' ' || (c) == '\t' || (c) == '\n')
        int kind = KIND_OTHER;
        if ((c0 == ' ' || c0 == '\t') && n > 1) {
            c->status = STATUS_INDENTED;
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
        case KIND_V: result = float_line(p + 1, le, limit, &c->rows[0], 3, 7, line); c->seen[0]++; break;
        case KIND_VT: result = float_line(p + 2, le, limit, &c->rows[1], 1, 3, line); c->seen[1]++; break;
        case KIND_VN: result = float_line(p + 2, le, limit, &c->rows[2], 3, 3, line); c->seen[2]++; break;
        case KIND_F: result = face_line(p + 1, le, limit, &c->faces, c->seen, line); break;
        case KIND_NAME:
            PUSH(c->name_lines, int64_t, line);
            if (copy_names) {
                PUSH(c->name_starts, int64_t, (int64_t)c->names.len);
                if (buf_reserve(&c->names, (size_t)n) < 0) goto nomemory;
                memcpy(c->names.data + c->names.len, p, (size_t)n);
                c->names.len += (size_t)n;
                PUSH(c->name_ends, int64_t, (int64_t)c->names.len);
            } else {
                PUSH(c->name_starts, int64_t, (int64_t)(p - name_base));
                PUSH(c->name_ends, int64_t, (int64_t)(le - name_base));
            }
            break;
        default: break;
        }
        if (result) {
            c->status = result == -2 ? -2 : STATUS_FALLBACK;
            break;
        }
        p = le + 1;
        line++;
    }
    c->lines = line;
    return c->status;
nomemory:
    c->lines = line;
    c->status = -2;
    return -2;
}

/* Scan one chunk of a buffer (no Python API: runs without the GIL). */
static void *scan_chunk(void *arg) {
    Chunk *c = arg;
    chunk_start(c, (size_t)(c->end - c->begin));
    scan_lines(c, c->begin, c->end, c->limit, c->file, 0);
    return NULL;
}

/* plain_lines' test over [s, end). */
static int plain_bytes(const char *s, const char *end) {
    if (memchr(s, '\r', (size_t)(end - s)) != NULL) return 0;
    for (const char *q = s; (q = memchr(q, '\\', (size_t)(end - q))) != NULL; q++)
        if (q + 1 < end && q[1] == '\n') return 0;
    return 1;
}

#define MAX_CHUNKS 64
#define MIN_CHUNK_BYTES ((Py_ssize_t)1 << 22) /* below 4 MB a thread costs more than it saves */

/* pread until len bytes of fd at offset are in dst, the file ends, or a read fails: the bytes read
 * (*error: 0, or the failing read's errno). */
static size_t read_fully(int fd, unsigned char *dst, size_t len, size_t offset, int *error) {
    size_t got = 0;
    *error = 0;
    while (got < len) {
        ssize_t n = pread(fd, dst + got, len - got, (off_t)(offset + got));
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) *error = errno;
        if (n <= 0) break; /* an error, or the file ends early */
        got += (size_t)n;
    }
    return got;
}

/* How many chunks (threads) for `size` bytes: `threads` (1..MAX_CHUNKS), fewer when a chunk would hold
 * less than min_chunk bytes (below 4 MB a thread costs more than it saves). */
static int chunk_count(int threads, Py_ssize_t size, Py_ssize_t min_chunk) {
    int n = threads < 1 ? 1 : threads > MAX_CHUNKS ? MAX_CHUNKS : threads;
    if (size / min_chunk < n) n = size / min_chunk > 1 ? (int)(size / min_chunk) : 1;
    return n;
}

/* Scan one chunk of a file as it is read (scan_obj_fd; no Python API): its bytes go through one buffer of
 * about c->piece bytes (grown for a longer line), whole lines scanned as they arrive, so the file's text
 * never takes memory of its own (74 MB of fresh pages for a 517k-triangle OBJ, whose first touch cost
 * more than the copy) and is scanned while still in cache. A chunk after the first skips to its first line
 * end at or past c->from; it takes every line that starts at or before c->to (the line crossing c->to is
 * its last), which are exactly the lines scan_obj's cut gives it. A CR or a backslash before a line end
 * stops it (STATUS_NOT_PLAIN: the caller normalises the text and scans that); so does a file shorter than
 * c->size (STATUS_CHANGED) or a read error (STATUS_CHANGED: the reader reads again and reports it). */
static void *scan_chunk_fd(void *arg) {
    Chunk *c = arg;
    chunk_start(c, c->to == SIZE_MAX ? c->size - c->from : c->to - c->from);
    size_t cap = c->piece + 16, carry = 0; /* carry: a partial line kept from the previous read */
    unsigned char *buf = malloc(cap);
    if (!buf) {
        c->status = -2;
        return NULL;
    }
    size_t pos = c->from;    /* the file offset of the next read */
    size_t offset = c->from; /* the file offset of buf[0] */
    int skipping = c->from > 0;
    for (;;) {
        if (__atomic_load_n(c->stop, __ATOMIC_RELAXED)) break; /* another chunk's finding: the file is read whole */
        if (cap - carry < c->piece + 16) { /* a line longer than the room left: grow */
            unsigned char *bigger = cap <= SIZE_MAX / 2 ? realloc(buf, cap * 2) : NULL;
            if (!bigger) {
                c->status = -2;
                break;
            }
            buf = bigger, cap *= 2;
        }
        size_t room = cap - carry - 16, want = c->size - pos < room ? c->size - pos : room;
        int error;
        size_t got = read_fully(c->fd, buf + carry, want, pos, &error);
        if (got < want) { /* shorter than its size said (it changed), or unreadable: the reader reads again */
            c->status = STATUS_CHANGED;
            break;
        }
        pos += got;
        size_t have = carry + got;
        int at_end = pos == c->size;
        if (at_end && (have == 0 || buf[have - 1] != '\n')) buf[have++] = '\n'; /* as read_file adds */
        unsigned char *p = buf, *data_end = buf + have;
        if (skipping) { /* to the first line end at or past c->from: the lines before are the previous chunk's */
            unsigned char *nl = memchr(buf, '\n', have);
            if (!nl) {
                if (at_end) break; /* no line starts in this chunk */
                offset += have, carry = 0;
                continue;
            }
            p = nl + 1;
            skipping = 0;
        }
        unsigned char *last = data_end > p ? memrchr(p, '\n', (size_t)(data_end - p)) : NULL;
        unsigned char *lines_end = last ? last + 1 : p; /* the whole lines read so far */
        int done = at_end;
        if (c->to != SIZE_MAX) { /* this chunk's lines start at or before c->to */
            if (offset + (size_t)(p - buf) > c->to) {
                lines_end = p, done = 1;
            } else if (c->to - offset < (size_t)(lines_end - buf)) {
                unsigned char *cut = buf + (c->to - offset); /* a line end follows, at or before lines_end - 1 */
                lines_end = (unsigned char *)memchr(cut, '\n', (size_t)(lines_end - cut)) + 1;
                done = 1;
            }
        }
        if (!plain_bytes((const char *)p, (const char *)lines_end)) {
            c->status = STATUS_NOT_PLAIN;
            break;
        }
        if (lines_end > p && scan_lines(c, p, lines_end, data_end, NULL, 1)) break;
        if (done) break;
        carry = (size_t)(data_end - lines_end);
        memmove(buf, lines_end, carry);
        offset += (size_t)(lines_end - buf);
    }
    if (c->status) __atomic_store_n(c->stop, 1, __ATOMIC_RELAXED);
    free(buf);
    return NULL;
}

/* Append src to dst (src is emptied); 0, or -1 when memory ran out. A large dst grows by realloc, which
 * for a mapped block moves pages rather than bytes, so only the later chunks' bytes are copied. */
static int append(Buf *dst, Buf *src) {
    if (buf_reserve(dst, src->len) < 0) return -1;
    if (src->len) memcpy(dst->data + dst->len, src->data, src->len);
    dst->len += src->len;
    free(src->data);
    src->data = NULL;
    src->len = src->cap = 0;
    return 0;
}

/* Add base to the int64 values [from, len) of b (a chunk's line indices, made the file's). */
static void shift(Buf *b, size_t from, int64_t base) {
    int64_t *v = (int64_t *)b->data;
    for (size_t i = from / sizeof(int64_t), n = b->len / sizeof(int64_t); i < n; i++) v[i] += base;
}


/* The arrays of a chunk the join concatenates, one "field" each, and how a later chunk's values are made
 * the file's: as they are, line indices shifted by the lines before the chunk, or face indices of one
 * column whose tagged negative ones count back from the chunk's start. */
enum { JOIN_PLAIN, JOIN_LINES, JOIN_COLUMN, JOIN_NAMES };
#define JOIN_FIELDS 19

static Buf *join_field_of(Chunk *c, int field, int *kind, int *k) {
    *k = 0;
    *kind = JOIN_PLAIN;
    if (field < 9) { /* v, vt, vn rows: values, counts, lines */
        Rows *r = &c->rows[field / 3];
        if (field % 3 == 0) return &r->values;
        if (field % 3 == 1) return &r->counts;
        *kind = JOIN_LINES;
        return &r->lines;
    }
    switch (field) {
    case 9: *kind = JOIN_LINES; return &c->faces.lines;
    case 10: return &c->faces.counts;
    case 11: return &c->faces.codes;
    case 12: case 13: case 14: *kind = JOIN_COLUMN; *k = field - 12; return &c->faces.column[field - 12];
    case 15: *kind = JOIN_LINES; return &c->name_lines;
    case 16: *kind = JOIN_NAMES; return &c->name_starts;
    case 17: *kind = JOIN_NAMES; return &c->name_ends;
    default: return &c->names;
    }
}

typedef struct {
    Chunk *chunks;
    int n_chunks;
    const int64_t *line_base;   /* lines before each chunk */
    const int64_t *name_base;   /* bytes of copied o/g lines (Chunk.names) before each chunk */
    int64_t (*seen_base)[3];    /* v, vt, vn lines before each chunk */
    const int *order;           /* the fields, largest first */
    int next;                   /* the next field of order to take (atomic) */
    int status[JOIN_FIELDS];
} Join;

/* One field of every chunk into chunks[0]'s, in file order: 0, STATUS_FALLBACK (a negative face index
 * reaching before the first line: the reference names it) or -2 (out of memory). */
static int join_field(Join *j, int field) {
    int kind, k;
    Buf *dst = join_field_of(&j->chunks[0], field, &kind, &k);
    if (kind == JOIN_COLUMN && j->chunks[0].faces.lazy[k] != LAZY_STORED) return 0; /* unwritten in every chunk */
    for (int c = 0; c < j->n_chunks; c++) {
        Buf *b = join_field_of(&j->chunks[c], field, &kind, &k);
        if (kind == JOIN_COLUMN && j->chunks[c].faces.negative[k]) {
            int64_t *index = (int64_t *)b->data, base = j->seen_base[c][k];
            for (size_t i = 0, n = b->len / sizeof(int64_t); i < n; i++) {
                if (index[i] >= 0) continue;
                index[i] = index[i] - NEGATIVE_TAG + base;
                if (index[i] < 0) return STATUS_FALLBACK;
            }
        }
        if (c > 0) {
            size_t from = dst->len;
            if (append(dst, b) < 0) return -2;
            if (kind == JOIN_LINES) shift(dst, from, j->line_base[c]);
            if (kind == JOIN_NAMES) shift(dst, from, j->name_base[c]);
        }
    }
    return 0;
}

static void *join_worker(void *arg) {
    Join *j = arg;
    for (;;) {
        int i = __atomic_fetch_add(&j->next, 1, __ATOMIC_RELAXED);
        if (i >= JOIN_FIELDS) break;
        j->status[j->order[i]] = join_field(j, j->order[i]);
    }
    return NULL;
}

/* Join the chunks into chunks[0], in file order: line indices and face indices made the file's. Each field
 * is its own job, taken largest first by up to `threads` threads (the copies are most of the join: about a
 * third of a two-chunk scan's time on one thread), so the result is the same whatever the threads. Returns
 * 0, STATUS_FALLBACK (a face index outside its table: the reference names it) or -2 (out of memory). */
static int join_chunks(Chunk *chunks, int n_chunks, int threads) {
    Chunk *first = &chunks[0];
    int64_t line_base[MAX_CHUNKS], seen_base[MAX_CHUNKS][3], name_base[MAX_CHUNKS];
    int64_t lines = 0, seen[3] = {0, 0, 0}, names = 0;
    for (int c = 0; c < n_chunks; c++) {
        line_base[c] = lines;
        name_base[c] = names;
        names += (int64_t)chunks[c].names.len;
        for (int k = 0; k < 3; k++) seen_base[c][k] = seen[k];
        lines += chunks[c].lines;
        for (int k = 0; k < 3; k++) seen[k] += chunks[c].seen[k];
        if (c > 0)
            for (int k = 0; k < 3; k++)
                if (chunks[c].faces.largest[k] > first->faces.largest[k]) first->faces.largest[k] = chunks[c].faces.largest[k];
    }
    for (int k = 1; k < 3; k++) { /* a lazy column (LAZY_*) stays unwritten only if it is so in every chunk */
        int stored = 0, same = 0, absent = 0;
        for (int c = 0; c < n_chunks; c++) {
            int lazy = chunks[c].faces.lazy[k];
            stored |= lazy == LAZY_STORED, same |= lazy == LAZY_SAME, absent |= lazy == LAZY_ABSENT;
        }
        if (stored || (same && absent)) { /* written out here, before the join's threads move v's columns */
            for (int c = 0; c < n_chunks; c++)
                if (store_column(&chunks[c].faces, k, chunks[c].faces.column[0].len / sizeof(int64_t)) < 0)
                    return -2;
        } else {
            first->faces.lazy[k] = same ? LAZY_SAME : absent ? LAZY_ABSENT : LAZY_EMPTY;
        }
    }
    Join j = {chunks, n_chunks, line_base, name_base, seen_base, NULL, 0, {0}};
    int order[JOIN_FIELDS];
    size_t bytes[JOIN_FIELDS];
    for (int f = 0; f < JOIN_FIELDS; f++) { /* largest first: the face columns, then the values */
        int kind, k;
        bytes[f] = 0;
        for (int c = 1; c < n_chunks; c++) bytes[f] += join_field_of(&chunks[c], f, &kind, &k)->len;
        int at = f;
        while (at > 0 && bytes[order[at - 1]] < bytes[f]) {
            order[at] = order[at - 1];
            at--;
        }
        order[at] = f;
    }
    j.order = order;
    if (n_chunks > 1) {
        int n_threads = threads < 1 ? 1 : threads > JOIN_FIELDS ? JOIN_FIELDS : threads;
        pthread_t workers[JOIN_FIELDS];
        int started[JOIN_FIELDS] = {0};
        for (int t = 1; t < n_threads; t++) started[t] = pthread_create(&workers[t], NULL, join_worker, &j) == 0;
        join_worker(&j); /* this thread takes fields too; whatever a thread failed to start leaves, it takes */
        for (int t = 1; t < n_threads; t++)
            if (started[t]) pthread_join(workers[t], NULL);
    } else {
        join_worker(&j);
    }
    for (int f = 0; f < JOIN_FIELDS; f++) /* the lowest field's finding: the same whatever the threads */
        if (j.status[f]) return j.status[f];
    for (int k = 0; k < 3; k++) { /* an index beyond the last line: the reference names it */
        first->seen[k] = seen[k];
        if (first->faces.largest[k] >= seen[k]) return STATUS_FALLBACK;
    }
    first->lines = lines;
    return 0;
}


/* Each chunk scanned by fn on a thread of its own (the first here; one whose thread cannot be had, here
 * after), then the first finding in file order, else the join (no Python API: call without the GIL). */
static int run_chunks(Chunk *chunks, int n_chunks, void *(*fn)(void *)) {
    pthread_t workers[MAX_CHUNKS];
    int started[MAX_CHUNKS] = {0}, status = 0;
    for (int c = 1; c < n_chunks; c++) started[c] = pthread_create(&workers[c], NULL, fn, &chunks[c]) == 0;
    fn(&chunks[0]);
    for (int c = 1; c < n_chunks; c++) {
        if (started[c]) pthread_join(workers[c], NULL);
        else fn(&chunks[c]);
    }
    for (int c = 0; c < n_chunks && !status; c++) status = chunks[c].status;
    if (!status) status = join_chunks(chunks, n_chunks, n_chunks);
    return status;
}

/* The joined chunks as scan_obj's tuple (their memory handed to Blocks), or the status as an int. With
 * `names`, *names gets the copied o/g lines (scan_obj_fd). */
static PyObject *scan_result(Chunk *chunks, int n_chunks, int status, PyObject **names) {
    if (status) {
        for (int c = 0; c < n_chunks; c++) free_chunk(&chunks[c]);
        if (status == -2) return PyErr_NoMemory();
        return PyLong_FromLong(status);
    }
    for (int c = 1; c < n_chunks; c++) free_chunk(&chunks[c]); /* emptied by the join */
    Chunk *first = &chunks[0];
    if (names) {
        *names = buf_to_bytes(&first->names);
        if (!*names) {
            free_chunk(first);
            return NULL;
        }
    } else {
        free(first->names.data);
        first->names.data = NULL;
    }
    Buf *all[] = {&first->rows[0].values, &first->rows[0].counts, &first->rows[0].lines, &first->rows[1].values,
                  &first->rows[1].counts, &first->rows[1].lines, &first->rows[2].values, &first->rows[2].counts,
                  &first->rows[2].lines, &first->faces.lines, &first->faces.counts, &first->faces.codes,
                  &first->faces.column[0], &first->faces.column[1], &first->faces.column[2], &first->name_lines,
                  &first->name_starts, &first->name_ends};
    const int n = (int)(sizeof(all) / sizeof(all[0]));
    PyObject *out = PyTuple_New(n);
    if (!out) {
        free_chunk(first);
        if (names) Py_CLEAR(*names);
        return NULL;
    }
    int failed = 0;
    size_t corners = first->faces.column[0].len / sizeof(int64_t);
    for (int i = 0; i < n; i++) {
        PyObject *item = NULL;
        int lazy = i == 13 || i == 14 ? first->faces.lazy[i - 12] : LAZY_STORED;
        if (!failed && (lazy == LAZY_SAME || lazy == LAZY_ABSENT)) {
            if (lazy == LAZY_SAME) { /* the v column itself (item 12, made just before) */
                item = PyTuple_GET_ITEM(out, 12);
                Py_XINCREF(item);
            } else { /* zeros: calloc's pages cost nothing until read, and nothing reads an absent field */
                Buf zeros = {calloc(corners ? corners : 1, sizeof(int64_t)), corners * sizeof(int64_t),
                             (corners ? corners : 1) * sizeof(int64_t)};
                item = zeros.data ? buf_to_bytes(&zeros) : PyErr_NoMemory();
            }
            if (!item) failed = 1;
            else PyTuple_SET_ITEM(out, i, item);
            continue;
        }
        item = failed ? NULL : buf_to_bytes(all[i]);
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
        if (names) Py_CLEAR(*names);
        return NULL;
    }
    return out;
}

PyDoc_STRVAR(scan_obj_doc,
"scan_obj(buffer, threads=1, min_chunk=4 MiB) -> int | tuple\n\n"
"One pass over an OBJ file's bytes (CR-free, backslash continuations joined, ending with a newline),\n"
"without the GIL, in up to threads chunks of at least min_chunk bytes, each on its own thread (the\n"
"result does not depend on either: the tests cut small files into many chunks).\n"
"Returns 1 when a line is indented (the caller strips the lines and scans again), 2 when the reference\n"
"parser must read the file, or a tuple of buffers (writable, each the only owner of its memory): for v, vt and vn each (values float64, numbers\n"
"per line uint8, line indices int64); then faces (line indices int64, corners per face int64, corner\n"
"form per face uint8, and the 0-based v, vt, vn index of every corner (int64 each, zero where absent;\n"
"negative ones resolved, all in range; the vt or vn entry is the v entry itself when every corner has\n"
"that index equal to v's), then o/g lines (line indices, starts, ends; int64).");

static PyObject *scan_obj(PyObject *self, PyObject *args) {
    PyObject *source;
    int threads = 1;
    Py_ssize_t min_chunk = MIN_CHUNK_BYTES;
    if (!PyArg_ParseTuple(args, "O|in:scan_obj", &source, &threads, &min_chunk)) return NULL;
    if (min_chunk < 1) min_chunk = 1;
    Py_buffer view;
    if (PyObject_GetBuffer(source, &view, PyBUF_SIMPLE) < 0) return NULL;
    const unsigned char *s = view.buf, *end = s + view.len;
    if (view.len == 0 || end[-1] != '\n') {
        PyBuffer_Release(&view);
        return PyLong_FromLong(STATUS_FALLBACK);
    }
    int n_chunks = chunk_count(threads, view.len, min_chunk);
    Chunk chunks[MAX_CHUNKS];
    memset(chunks, 0, sizeof(chunks));
    const unsigned char *begin = s;
    for (int c = 0; c < n_chunks; c++) { /* cut after the first line end at or past each equal share */
        const unsigned char *cut = end;
        if (c + 1 < n_chunks) {
            const unsigned char *target = s + (size_t)view.len / (size_t)n_chunks * (size_t)(c + 1);
            if (target < begin) target = begin;
            if (target < end) cut = (const unsigned char *)memchr(target, '\n', (size_t)(end - target)) + 1;
            /* (found: end[-1] is a line end) */
        }
        chunks[c].begin = begin;
        chunks[c].end = cut;
        chunks[c].file = s;
        chunks[c].limit = end;
        begin = cut;
    }
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = run_chunks(chunks, n_chunks, scan_chunk);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&view);
    return scan_result(chunks, n_chunks, status, NULL);
}

PyDoc_STRVAR(scan_obj_fd_doc,
"scan_obj_fd(fd, size, threads=1, min_chunk=4 MiB, piece=2 MiB) -> (tuple, Block) | None\n\n"
"scan_obj of the first size bytes of the open file fd (from offset 0, a newline added when they do not end\n"
"with one), read as it is scanned: each chunk's thread reads its part piece bytes at a time through one\n"
"buffer, so the text takes no memory of its own. Returns scan_obj's tuple with a Block of the o/g lines'\n"
"bytes (its name starts and ends are offsets there, not in the file), the same whatever threads,\n"
"min_chunk and piece; or None when the file must be read whole and given to scan_obj: its text needs\n"
"normalising (a CR, a backslash before a newline), scan_obj would not read it (1 or 2: indented lines, or\n"
"the reference parser's), it holds fewer bytes than size (it changed) or a read failed.");

static PyObject *scan_obj_fd(PyObject *self, PyObject *args) {
    int fd, threads = 1;
    Py_ssize_t size, min_chunk = MIN_CHUNK_BYTES, piece = (Py_ssize_t)2 << 20;
    (void)self;
    if (!PyArg_ParseTuple(args, "in|inn:scan_obj_fd", &fd, &size, &threads, &min_chunk, &piece)) return NULL;
    if (size < 0 || piece < 1) {
        PyErr_SetString(PyExc_ValueError, "size must be >= 0 and piece >= 1");
        return NULL;
    }
    if (min_chunk < 1) min_chunk = 1;
    int n_chunks = chunk_count(threads, size, min_chunk);
    Chunk chunks[MAX_CHUNKS];
    memset(chunks, 0, sizeof(chunks));
    size_t share = (size_t)size / (size_t)n_chunks;
    int stop = 0;
    for (int c = 0; c < n_chunks; c++) {
        chunks[c].fd = fd;
        chunks[c].size = (size_t)size;
        chunks[c].from = share * (size_t)c;
        chunks[c].to = c + 1 < n_chunks ? share * (size_t)(c + 1) : SIZE_MAX;
        size_t part = (c + 1 < n_chunks ? share : (size_t)size - chunks[c].from) + 4096; /* no bigger buffer */
        chunks[c].piece = (size_t)piece < part ? (size_t)piece : part;
        chunks[c].stop = &stop;
    }
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = run_chunks(chunks, n_chunks, scan_chunk_fd);
    Py_END_ALLOW_THREADS
    if (status && status != -2) { /* which finding came first depends on the pieces: the caller reads it whole */
        for (int c = 0; c < n_chunks; c++) free_chunk(&chunks[c]);
        Py_RETURN_NONE;
    }
    PyObject *names = NULL;
    PyObject *result = scan_result(chunks, n_chunks, status, &names);
    if (!result) return NULL;
    return Py_BuildValue("(NN)", result, names);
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
        int status = parse_float(q, t, end, &value);
        if (status == -2) goto nomemory;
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
/* reading a file into memory the scan's way */
/* One part of a file read by one thread: [offset, offset + len) into dst; got and error say how it went. */
typedef struct {
    int fd;
    char *dst;
    size_t offset, len, got;
    int error;
    int plain; /* no CR and no backslash before a newline inside the part (its bytes still in cache) */
} ReadPart;


static void *read_part(void *arg) {
    ReadPart *r = arg;
    r->got = read_fully(r->fd, (unsigned char *)r->dst, r->len, r->offset, &r->error);
    r->plain = plain_bytes(r->dst, r->dst + r->got);
    return NULL;
}

PyDoc_STRVAR(read_file_doc,
"read_file(fd, size, threads=1) -> (Block, bool) | None\n\n"
"The first size bytes of the open file fd (read from offset 0, without the GIL, in up to threads parts of\n"
"at least 4 MiB read at once) as a buffer, with a newline appended when they do not end with one (an\n"
"OBJ scan's input), and whether that buffer's lines are plain (plain_lines, checked by each part's thread\n"
"as it reads); None when the file holds fewer bytes (it changed). The memory is advised to use huge\n"
"pages, like the scan's own arrays: a 74 MB file cost 18k page faults read into a bytes object.");

static PyObject *read_file(PyObject *self, PyObject *args) {
    int fd, threads = 1;
    Py_ssize_t size;
    (void)self;
    if (!PyArg_ParseTuple(args, "in|i:read_file", &fd, &size, &threads)) return NULL;
    if (size < 0) {
        PyErr_SetString(PyExc_ValueError, "size must be >= 0");
        return NULL;
    }
    Buf b = {0};
    if (buf_reserve(&b, (size_t)size + 1) < 0) return PyErr_NoMemory();
    int n_parts = chunk_count(threads, size, MIN_CHUNK_BYTES);
    ReadPart parts[MAX_CHUNKS];
    size_t share = (size_t)size / (size_t)n_parts;
    for (int i = 0; i < n_parts; i++) {
        size_t offset = share * (size_t)i;
        parts[i] = (ReadPart){fd, b.data + offset, offset, i + 1 < n_parts ? share : (size_t)size - offset, 0, 0, 1};
    }
    int error = 0, short_read = 0;
    Py_BEGIN_ALLOW_THREADS
    pthread_t workers[MAX_CHUNKS];
    int started[MAX_CHUNKS] = {0};
    for (int i = 1; i < n_parts; i++) started[i] = pthread_create(&workers[i], NULL, read_part, &parts[i]) == 0;
    read_part(&parts[0]);
    for (int i = 1; i < n_parts; i++) {
        if (started[i]) pthread_join(workers[i], NULL);
        else read_part(&parts[i]); /* no thread to be had: read it here */
    }
    for (int i = 0; i < n_parts; i++) {
        if (parts[i].error && !error) error = parts[i].error;
        if (parts[i].got < parts[i].len) short_read = 1;
    }
    Py_END_ALLOW_THREADS
    if (error || short_read) {
        free(b.data);
        if (!error) Py_RETURN_NONE;
        errno = error;
        return PyErr_SetFromErrno(PyExc_OSError);
    }
    int plain = 1;
    for (int i = 0; i < n_parts; i++) {
        plain &= parts[i].plain;
        if (i > 0 && b.data[parts[i].offset - 1] == '\\' && parts[i].len && b.data[parts[i].offset] == '\n')
            plain = 0; /* a continuation cut between two parts */
    }
    size_t got = (size_t)size;
    if (got == 0 || b.data[got - 1] != '\n') {
        if (got && b.data[got - 1] == '\\') plain = 0; /* the newline added ends a continuation */
        b.data[got++] = '\n';
    }
    b.len = got;
    PyObject *block = buf_to_bytes(&b);
    if (!block) return NULL;
    return Py_BuildValue("(NO)", block, plain ? Py_True : Py_False);
}

PyDoc_STRVAR(plain_lines_doc,
"plain_lines(buffer) -> bool\n\n"
"True when buffer has no CR and no backslash before a newline: its lines need no normalising before a\n"
"scan (bakekit.io.readahead.normalised_lines would return them as they are).");

static PyObject *plain_lines(PyObject *self, PyObject *arg) {
    (void)self;
    Py_buffer view;
    if (PyObject_GetBuffer(arg, &view, PyBUF_SIMPLE) < 0) return NULL;
    const char *s = view.buf, *end = s + view.len;
    int plain;
    Py_BEGIN_ALLOW_THREADS
    plain = plain_bytes(s, end);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&view);
    return PyBool_FromLong(plain);
}

/* ------------------------------------------------------------------------------------------------ */
static PyMethodDef methods[] = {
    {"scan_obj", scan_obj, METH_VARARGS, scan_obj_doc},
    {"scan_obj_fd", scan_obj_fd, METH_VARARGS, scan_obj_fd_doc},
    {"scan_numbers", scan_numbers, METH_O, scan_numbers_doc},
    {"ply_records", ply_records, METH_VARARGS, ply_records_doc},
    {"read_file", read_file, METH_VARARGS, read_file_doc},
    {"plain_lines", plain_lines, METH_O, plain_lines_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "bakekit._objparse",
    "The byte scan behind bakekit's OBJ and ASCII PLY readers (see bakekit/io/obj.py).", -1, methods,
};

PyMODINIT_FUNC PyInit__objparse(void) {
    if (PyType_Ready(&BlockType) < 0) return NULL;
    c_numeric = newlocale(LC_ALL_MASK, "C", (locale_t)0);
    if (!c_numeric) return PyErr_NoMemory();
    return PyModule_Create(&module);
}
