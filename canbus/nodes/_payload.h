/* The drive bank's payload checks and decoding (canbus/nodes/_drive_bank.c).
 *
 * A Layout is a DBC message whose signals are all little-endian integers of
 * at most 32 bits with a linear or identity conversion, value tables only on
 * unscaled ones (canbus.packer.c_fields reads it off the cantools Message),
 * with the bytes of its E2E CRC field, if any.  decode_payload() does what the codec's
 * receivers do with such a payload:
 *
 *   - the payload has the message's length;
 *   - the E2E CRC (CRC-16/CCITT-FALSE, continued from the CRC of the frame
 *     id's two bytes as canbus.crc.frame_crc does with binascii.crc_hqx) over
 *     every byte but the CRC field's equals the field;
 *   - every signal, decoded as cantools does (raw * scale + offset in
 *     doubles, or the raw integer for an identity conversion), lies in the
 *     range canbus.packer.accepted_range gives (the DBC range with cantools'
 *     slack) or, for a signal with a value table, is one of its raw values:
 *     the checks canbus.packer.TupleUnpacker makes.
 *
 * raw_field() is canbus.packer.LinearPacker's rounding.  The doubles are those
 * of Python's int * float + float and round((v - offset) / scale): (double)raw
 * is exact for 32 bits and the files are built without FMA contraction.
 */
#ifndef WELDEMU_PAYLOAD_H
#define WELDEMU_PAYLOAD_H

#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define MAX_SIGNALS 32
#define MAX_PAYLOAD 64
#define MAX_CHOICES 32

/* One signal (cantools start bit = its LSB in the little-endian payload). */
typedef struct {
    int start, length, is_signed, scaled;   /* scaled: raw * scale + offset; else the raw integer */
    double scale, offset, lo, hi;           /* lo..hi: the DBC range with cantools' slack */
    int choices;                            /* > 0: a value table (raw values in choice), checked on receive */
    int64_t choice[MAX_CHOICES];            /*      instead of the range; sending checks the range */
} Field;

typedef struct {
    Py_ssize_t length;                /* payload bytes */
    Py_ssize_t crc_start, crc_stop;   /* the CRC field's bytes; equal when the message has none */
    unsigned crc_seed;                /* the CRC after the frame id's two bytes */
    int fields;
    Field field[MAX_SIGNALS];         /* every signal of the message, in the DBC's order */
} Layout;

static unsigned short crc_table[256];

/* binascii.crc_hqx's table: CRC-CCITT, polynomial 0x1021, no reflection. Call once at module init. */
static inline void make_crc_table(void)
{
    for (unsigned i = 0; i < 256; i++) {
        unsigned crc = i << 8;
        for (int bit = 0; bit < 8; bit++) {
            crc = (crc & 0x8000) ? ((crc << 1) ^ 0x1021) : (crc << 1);
        }
        crc_table[i] = (unsigned short)(crc & 0xFFFF);
    }
}

static inline unsigned crc_hqx(const unsigned char *data, Py_ssize_t length, unsigned crc)
{
    for (Py_ssize_t i = 0; i < length; i++) {
        crc = ((crc << 8) & 0xFF00) ^ crc_table[((crc >> 8) ^ data[i]) & 0xFF];
    }
    return crc;
}

/* The raw integer of a field of at most 32 bits (two's complement when signed). */
static inline int64_t field_raw(const unsigned char *data, const Field *f)
{
    int first = f->start / 8, last = (f->start + f->length - 1) / 8;
    uint64_t word = 0;
    for (int i = last; i >= first; i--) {
        word = (word << 8) | data[i];
    }
    uint64_t raw = (word >> (f->start % 8)) & ((UINT64_C(1) << f->length) - 1);
    if (f->is_signed && (raw >> (f->length - 1))) {
        return (int64_t)raw - ((int64_t)1 << f->length);
    }
    return (int64_t)raw;
}

static inline int parse_field(PyObject *item, Field *f, Py_ssize_t length)
{
    PyObject *choices;
    if (!PyArg_ParseTuple(item, "iiipddddO!;field: (start, length, signed, scaled, scale, offset, lo, hi, choices)",
                          &f->start, &f->length, &f->is_signed, &f->scaled, &f->scale, &f->offset, &f->lo, &f->hi,
                          &PyTuple_Type, &choices)) {
        return -1;
    }
    if (f->length < 1 || f->length > 32 || f->start < 0 || f->start + f->length > 8 * length) {
        PyErr_Format(PyExc_ValueError, "field at bit %d of %d bits: outside 1..32 bits of the payload",
                     f->start, f->length);
        return -1;
    }
    Py_ssize_t count = PyTuple_GET_SIZE(choices);
    if (count > MAX_CHOICES || (count && f->scaled)) {
        PyErr_Format(PyExc_ValueError, "field at bit %d: at most %d choices, of a raw (unscaled) signal",
                     f->start, MAX_CHOICES);
        return -1;
    }
    for (Py_ssize_t i = 0; i < count; i++) {
        f->choice[i] = PyLong_AsLongLong(PyTuple_GET_ITEM(choices, i));
        if (f->choice[i] == -1 && PyErr_Occurred()) {
            return -1;
        }
    }
    f->choices = (int)count;
    return 0;
}

/* The receive check of one decoded field: in its value table if it has one, else in its range. */
static inline int field_accepted(const Field *f, double value, int64_t raw)
{
    if (f->choices) {
        for (int i = 0; i < f->choices; i++) {
            if (f->choice[i] == raw) {
                return 1;
            }
        }
        return 0;
    }
    return f->lo <= value && value <= f->hi;
}

/* The raw field of a canbus.packer.LinearPacker: round((value - offset) / scale), Python's round
 * being nearbyint in the default rounding mode (half to even), masked to the field. */
static inline uint64_t raw_field(double value, double offset, double scale, uint64_t mask)
{
    return (uint64_t)(int64_t)nearbyint((value - offset) / scale) & mask;
}

/* Fill ``layout`` from Python values: ``fields`` is a tuple of parse_field tuples. */
static inline int parse_layout(Layout *layout, Py_ssize_t length, Py_ssize_t crc_start, Py_ssize_t crc_stop,
                        unsigned crc_seed, PyObject *fields)
{
    Py_ssize_t n_fields = PyTuple_GET_SIZE(fields);
    if (length < 1 || length > MAX_PAYLOAD || !(0 <= crc_start && crc_start <= crc_stop && crc_stop <= length)
            || n_fields < 1 || n_fields > MAX_SIGNALS) {
        PyErr_SetString(PyExc_ValueError, "payload layout: inconsistent length, CRC bytes or field count");
        return -1;
    }
    for (Py_ssize_t k = 0; k < n_fields; k++) {
        if (parse_field(PyTuple_GET_ITEM(fields, k), &layout->field[k], length) < 0) {
            return -1;
        }
    }
    layout->length = length;
    layout->crc_start = crc_start;
    layout->crc_stop = crc_stop;
    layout->crc_seed = crc_seed & 0xFFFF;
    layout->fields = (int)n_fields;
    return 0;
}

/* 1 when ``data`` (``length`` bytes) passes the checks above, with every signal's value and raw
 * integer in ``value`` and ``raw`` (MAX_SIGNALS each); 0 otherwise. */
static inline int decode_payload(const Layout *layout, const unsigned char *data, Py_ssize_t length,
                          double *value, int64_t *raw)
{
    if (length != layout->length) {
        return 0;
    }
    if (layout->crc_stop > layout->crc_start) {
        unsigned crc = crc_hqx(data, layout->crc_start, layout->crc_seed);
        crc = crc_hqx(data + layout->crc_stop, length - layout->crc_stop, crc);
        unsigned carried = 0;
        for (Py_ssize_t i = layout->crc_stop - 1; i >= layout->crc_start; i--) {
            carried = (carried << 8) | data[i];
        }
        if (carried != crc) {
            return 0;
        }
    }
    for (int k = 0; k < layout->fields; k++) {
        const Field *f = &layout->field[k];
        raw[k] = field_raw(data, f);
        value[k] = f->scaled ? (double)raw[k] * f->scale + f->offset : (double)raw[k];
        if (!field_accepted(f, value[k], raw[k])) {
            return 0;
        }
    }
    return 1;
}

#endif
