/* C fast path of the codec's typed tick frames: canbus.codec, through canbus.packer.payload_codec.
 *
 * A PayloadCodec is one DBC message (its Layout, see _payload.h) and the
 * signals a caller exchanges with it, in the caller's order.
 *
 * values(msg) does in one call what the codec's Python fast path does for a
 * received can.Message: the frame must be a data frame with the message's
 * standard id, then decode_payload() checks length, E2E CRC and every
 * signal's range.  It returns the signals as a tuple (floats for scaled
 * signals, ints for identity ones: what cantools' decode gives), or None for
 * any frame it does not accept; the codec's general path then decides and
 * names the reason.
 *
 * pack(values) is the payload LinearPacker packs for those values, CRC
 * filled in, or None when a value is not a plain int or float or is outside
 * its range: the codec then calls LinearPacker, which raises cantools' error.
 *
 * tests/test_can_payload_codec.py compares both with cantools and with the
 * Python path on valid, corrupted and out-of-range frames and values.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

#include "_payload.h"

#ifdef __FAST_MATH__
#error "-ffast-math breaks the bit-for-bit equality with cantools"
#endif

typedef struct {
    PyObject_HEAD
    long frame_id;
    Layout layout;
    int signals;
    int index[MAX_SIGNALS];             /* the caller's signals, as indices into layout.field */
    unsigned char given[MAX_SIGNALS];   /* by field: one of the caller's signals */
} PayloadCodec;

static PyObject *attr_arbitration_id, *attr_is_extended_id, *attr_is_error_frame, *attr_is_remote_frame, *attr_data;

static int PayloadCodec_init(PayloadCodec *self, PyObject *args, PyObject *kwds)
{
    static char *keywords[] = {"frame_id", "length", "crc_start", "crc_stop", "crc_seed", "fields", "signals", NULL};
    long frame_id;
    Py_ssize_t length, crc_start, crc_stop;
    unsigned int crc_seed;
    PyObject *fields, *signals;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "lnnnIO!O!", keywords, &frame_id, &length, &crc_start, &crc_stop,
                                     &crc_seed, &PyTuple_Type, &fields, &PyTuple_Type, &signals)) {
        return -1;
    }
    if (parse_layout(&self->layout, length, crc_start, crc_stop, crc_seed, fields) < 0) {
        return -1;
    }
    Py_ssize_t count = PyTuple_GET_SIZE(signals);
    if (count < 1 || count > MAX_SIGNALS) {
        PyErr_SetString(PyExc_ValueError, "PayloadCodec: 1..32 signals");
        return -1;
    }
    memset(self->given, 0, sizeof self->given);
    for (Py_ssize_t k = 0; k < count; k++) {
        long index = PyLong_AsLong(PyTuple_GET_ITEM(signals, k));
        if (index == -1 && PyErr_Occurred()) {
            return -1;
        }
        if (index < 0 || index >= self->layout.fields) {
            PyErr_Format(PyExc_ValueError, "PayloadCodec: signal index %ld outside 0..%d", index,
                         self->layout.fields - 1);
            return -1;
        }
        if (self->given[index]) {
            PyErr_Format(PyExc_ValueError, "PayloadCodec: signal index %ld given twice", index);
            return -1;
        }
        self->index[k] = (int)index;
        self->given[index] = 1;
    }
    self->signals = (int)count;
    self->frame_id = frame_id;
    return 0;
}

/* 1 when attribute ``name`` of ``msg`` is true, 0 when false, -1 on error. */
static int flag(PyObject *msg, PyObject *name)
{
    PyObject *value = PyObject_GetAttr(msg, name);
    if (value == NULL) {
        return -1;
    }
    int truth = PyObject_IsTrue(value);
    Py_DECREF(value);
    return truth;
}

/* values(msg) -> tuple | None (see the file's comment). */
static PyObject *PayloadCodec_values(PayloadCodec *self, PyObject *msg)
{
    PyObject *id_object = PyObject_GetAttr(msg, attr_arbitration_id);
    if (id_object == NULL) {
        return NULL;
    }
    long frame_id = PyLong_AsLong(id_object);
    Py_DECREF(id_object);
    if (frame_id == -1 && PyErr_Occurred()) {
        return NULL;
    }
    if (frame_id != self->frame_id) {
        Py_RETURN_NONE;
    }
    PyObject *names[] = {attr_is_extended_id, attr_is_error_frame, attr_is_remote_frame};
    for (int k = 0; k < 3; k++) {
        int truth = flag(msg, names[k]);
        if (truth < 0) {
            return NULL;
        }
        if (truth) {
            Py_RETURN_NONE;
        }
    }
    PyObject *data = PyObject_GetAttr(msg, attr_data);
    if (data == NULL) {
        return NULL;
    }
    Py_buffer view;
    int status = PyObject_GetBuffer(data, &view, PyBUF_SIMPLE);
    Py_DECREF(data);
    if (status < 0) {
        return NULL;
    }
    double value[MAX_SIGNALS];
    int64_t raw[MAX_SIGNALS];
    int ok = decode_payload(&self->layout, view.buf, view.len, value, raw);
    PyBuffer_Release(&view);
    if (!ok) {
        Py_RETURN_NONE;
    }
    PyObject *out = PyTuple_New(self->signals);
    if (out == NULL) {
        return NULL;
    }
    for (int k = 0; k < self->signals; k++) {
        int i = self->index[k];
        PyObject *item = self->layout.field[i].scaled ? PyFloat_FromDouble(value[i]) : PyLong_FromLongLong(raw[i]);
        if (item == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, k, item);
    }
    return out;
}

/* pack(values) -> bytes | None (see the file's comment). */
static PyObject *PayloadCodec_pack(PayloadCodec *self, PyObject *values)
{
    PyObject *sequence = PySequence_Fast(values, "pack: values must be a sequence");
    if (sequence == NULL) {
        return NULL;
    }
    if (PySequence_Fast_GET_SIZE(sequence) != self->signals) {
        Py_DECREF(sequence);
        PyErr_Format(PyExc_ValueError, "pack: %d values expected, got %zd", self->signals,
                     PySequence_Fast_GET_SIZE(sequence));
        return NULL;
    }
    double value[MAX_SIGNALS];
    int plain = 1;
    for (int k = 0; plain && k < self->signals; k++) {
        PyObject *item = PySequence_Fast_GET_ITEM(sequence, k);
        if (PyFloat_CheckExact(item)) {
            value[self->index[k]] = PyFloat_AS_DOUBLE(item);
        } else if (PyLong_CheckExact(item)) {
            int overflow;
            long long number = PyLong_AsLongLongAndOverflow(item, &overflow);
            plain = !overflow && -(1LL << 53) <= number && number <= (1LL << 53);   /* exact as a double */
            value[self->index[k]] = (double)number;
        } else {
            plain = 0;
        }
    }
    Py_DECREF(sequence);
    if (PyErr_Occurred()) {
        return NULL;
    }
    unsigned char out[MAX_PAYLOAD];
    if (!plain || !encode_payload(&self->layout, value, self->given, out)) {
        Py_RETURN_NONE;
    }
    return PyBytes_FromStringAndSize((const char *)out, self->layout.length);
}

static PyMethodDef PayloadCodec_methods[] = {
    {"values", (PyCFunction)PayloadCodec_values, METH_O, "values(msg) -> tuple of the signals, or None"},
    {"pack", (PyCFunction)PayloadCodec_pack, METH_O, "pack(values) -> payload bytes, or None"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject PayloadCodecType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "canbus._payload.PayloadCodec",
    .tp_basicsize = sizeof(PayloadCodec),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "PayloadCodec(frame_id, length, crc_start, crc_stop, crc_seed, fields, signals): "
              "one DBC message's receive checks, decode and encode (see canbus/packer.py).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)PayloadCodec_init,
    .tp_methods = PayloadCodec_methods,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "canbus._payload", "C fast path of the codec's typed tick frames.", -1, NULL,
};

PyMODINIT_FUNC PyInit__payload(void)
{
    make_crc_table();
    if ((attr_arbitration_id = PyUnicode_InternFromString("arbitration_id")) == NULL
            || (attr_is_extended_id = PyUnicode_InternFromString("is_extended_id")) == NULL
            || (attr_is_error_frame = PyUnicode_InternFromString("is_error_frame")) == NULL
            || (attr_is_remote_frame = PyUnicode_InternFromString("is_remote_frame")) == NULL
            || (attr_data = PyUnicode_InternFromString("data")) == NULL) {
        return NULL;
    }
    if (PyType_Ready(&PayloadCodecType) < 0) {
        return NULL;
    }
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) {
        return NULL;
    }
    if (PyModule_AddObjectRef(m, "PayloadCodec", (PyObject *)&PayloadCodecType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
