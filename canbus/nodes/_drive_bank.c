/* C fast path of the emulated drives' cyclic work in lockstep: canbus.nodes.bank.
 *
 * A DriveBank holds the per-SYNC state of N drives that are all in the steady
 * state (NMT operational, CiA 402 OPERATION_ENABLED, no fault injected, no
 * active error, jerk limit off) and does for them what drive.DriveNode does on
 * a JointSetpoints frame (_on_setpoints) and on a SYNC (_latch, _check,
 * _answer, _step with servo.ServoModel.step), producing the DriveFeedback
 * payloads.  Whatever the steady state does not cover (a counter that is not
 * an advance of 1..2, a missed setpoint, control bits that leave
 * OPERATION_ENABLED, a limit, jump or following-error fault, a position
 * outside DF<n>_ActualPos) makes the call return without changing anything,
 * and the caller hands the state back to the Python drives, which then take
 * the frame: the Python code stays the reference for every other case.
 *
 * Same floating-point operations in the same order as the Python reference,
 * built with -O2 -ffp-contract=off -fno-fast-math (no fused multiply-add);
 * Python's round() is nearbyint in the default rounding mode (half to even).
 * tests/test_drive_bank.py compares it with DriveNode frame by frame.
 *
 * setpoints_payload() takes the JointSetpoints payload itself, checked and
 * decoded as the codec's receivers do (decode_payload in _payload.h:
 * length, E2E CRC, every signal's range); any doubt and it returns False
 * without a change, and the caller takes the codec's path, which names the
 * reason. tests/test_drive_bank.py checks it against that path on valid,
 * corrupted and out-of-range payloads.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

#include "_payload.h"

#ifdef __FAST_MATH__
#error "-ffast-math breaks the bit-for-bit equality with the Python reference"
#endif

#define MAX_DRIVES 16
#define CTRL_VALUES 32          /* SP_Ctrl<n> is 5 bits */
#define DF_LENGTH 8

typedef struct {
    int index;                 /* of the drive's joint in JointSetpoints (DriveNode._index) */
    double position_rad, velocity_rad_s, acceleration_rad_s2;  /* servo.ServoModel */
    double target_rad, target_prev_rad;
    long fe_count;
    int sp_last;               /* AliveCounter.last (never None while banked) */
    long sp_lost;              /* AliveCounter.lost added while banked */
    int fault_reset_level;     /* Cia402Machine._fault_reset_level */
    int pending;               /* DriveNode._pending is not None */
    int pending_counter, pending_ctrl;
    double pending_target_rad;
} Drive;

typedef struct {
    PyObject_HEAD
    int count;
    /* JointSetpoints layout (layout_setpoints), for setpoints_payload */
    int sp_ready;
    Layout sp_layout;
    int sp_joints;
    int sp_position[MAX_DRIVES], sp_ctrl[MAX_DRIVES], sp_counter;   /* indices into sp_layout.field */
    /* DriveConfig and ServoLimits (shared by the banked drives) */
    double cycle_s, velocity_max, acceleration_max, position_gain, feedforward;
    double position_min, position_max, fe_window, target_window, jump_max;
    long fe_cycles;
    /* statusword bits */
    long word_enabled, word_fe, word_target_reached;
    long fault_reset_bit;      /* ids.Ctrl.FAULT_RESET */
    /* DF<n>_ActualPos and DF<n>_FollowingError: scale, offset, range; saturation of the error */
    double pos_scale, pos_offset, pos_lo, pos_hi;
    double fe_scale, fe_offset, fe_lo, fe_hi, fe_sat_lo, fe_sat_hi;
    unsigned char keep_enabled[CTRL_VALUES];  /* SP_Ctrl values that keep OPERATION_ENABLED */
    Drive drive[MAX_DRIVES];
} DriveBank;

/* servo.stopping_velocity without a jerk limit. */
static double stopping_velocity(double distance, double a, double dt)
{
    if (distance <= 0.0) {
        return 0.0;
    }
    return a * dt * (sqrt(0.25 + 2.0 * distance / (a * dt * dt)) - 0.5);
}

/* servo.ServoModel.step without a jerk limit. */
static void servo_step(const DriveBank *b, Drive *d, double target, double target_velocity)
{
    double dt = b->cycle_s;
    double a_max = b->acceleration_max;
    double error = target - d->position_rad;
    double distance = fabs(error);
    double v_fb = b->position_gain * distance;
    double v_stop = stopping_velocity(distance, a_max, dt);
    if (v_stop < v_fb) {
        v_fb = v_stop;
    }
    double v_ref = b->feedforward * target_velocity + copysign(v_fb, error);
    double v_max = b->velocity_max;
    if (v_ref < -v_max) {
        v_ref = -v_max;
    }
    if (v_ref > v_max) {
        v_ref = v_max;
    }
    double dv = v_ref - d->velocity_rad_s;
    double accel = dv / dt;
    if (accel < -a_max) {
        accel = -a_max;
    }
    if (accel > a_max) {
        accel = a_max;
    }
    d->acceleration_rad_s2 = accel;
    d->velocity_rad_s += accel * dt;
    d->position_rad += d->velocity_rad_s * dt;
}

/* The ints of tuple ``tuple`` (``count`` of them) into ``out``, each in 0..limit-1 (``what`` names them). */
static int parse_indices(PyObject *tuple, int *out, int count, int limit, const char *what)
{
    for (int k = 0; k < count; k++) {
        long index = PyLong_AsLong(PyTuple_GET_ITEM(tuple, k));
        if (index == -1 && PyErr_Occurred()) {
            return -1;
        }
        if (index < 0 || index >= limit) {
            PyErr_Format(PyExc_ValueError, "DriveBank: %s %ld outside 0..%d", what, index, limit - 1);
            return -1;
        }
        out[k] = (int)index;
    }
    return 0;
}

static int DriveBank_init(DriveBank *self, PyObject *args, PyObject *kwds)
{
    static char *keywords[] = {"indices", "config", "keep_enabled", "feedback", NULL};
    PyObject *indices, *config, *feedback;
    Py_buffer keep;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O!Oy*O", keywords, &PyTuple_Type, &indices, &config, &keep,
                                     &feedback)) {
        return -1;
    }
    Py_ssize_t count = PyTuple_GET_SIZE(indices);
    if (count < 1 || count > MAX_DRIVES || keep.len != CTRL_VALUES) {
        PyBuffer_Release(&keep);
        PyErr_Format(PyExc_ValueError, "DriveBank: 1..%d drives and %d keep_enabled flags", MAX_DRIVES,
                     CTRL_VALUES);
        return -1;
    }
    memcpy(self->keep_enabled, keep.buf, CTRL_VALUES);
    PyBuffer_Release(&keep);
    self->count = (int)count;
    if (!PyArg_ParseTuple(config, "ddddddddddlllll;config: 10 floats and 5 ints", &self->cycle_s,
                          &self->velocity_max, &self->acceleration_max, &self->position_gain, &self->feedforward,
                          &self->position_min, &self->position_max, &self->fe_window, &self->target_window,
                          &self->jump_max, &self->fe_cycles, &self->word_enabled, &self->word_fe,
                          &self->word_target_reached, &self->fault_reset_bit)) {
        return -1;
    }
    if (!PyArg_ParseTuple(feedback, "dddddddddd;feedback: 10 floats", &self->pos_scale, &self->pos_offset,
                          &self->pos_lo, &self->pos_hi, &self->fe_scale, &self->fe_offset, &self->fe_lo,
                          &self->fe_hi, &self->fe_sat_lo, &self->fe_sat_hi)) {
        return -1;
    }
    memset(self->drive, 0, sizeof self->drive);
    int index[MAX_DRIVES];
    if (parse_indices(indices, index, self->count, MAX_DRIVES, "joint index") < 0) {
        return -1;
    }
    for (int j = 0; j < self->count; j++) {
        self->drive[j].index = index[j];
    }
    return 0;
}

static int drive_index(DriveBank *self, int j)
{
    if (j < 0 || j >= self->count) {
        PyErr_Format(PyExc_IndexError, "drive index %d outside 0..%d", j, self->count - 1);
        return -1;
    }
    return 0;
}

/* load(j, (p, v, a, target, target_prev, fe_count, sp_last, fault_reset_level)): a Python drive's state. */
static PyObject *DriveBank_load(DriveBank *self, PyObject *args)
{
    int j;
    Drive d;
    memset(&d, 0, sizeof d);
    if (!PyArg_ParseTuple(args, "i(dddddlip)", &j, &d.position_rad, &d.velocity_rad_s, &d.acceleration_rad_s2,
                          &d.target_rad, &d.target_prev_rad, &d.fe_count, &d.sp_last, &d.fault_reset_level)) {
        return NULL;
    }
    if (drive_index(self, j) < 0) {
        return NULL;
    }
    d.index = self->drive[j].index;
    self->drive[j] = d;
    Py_RETURN_NONE;
}

/* state(j) -> (p, v, a, target, target_prev, fe_count, sp_last, sp_lost, fault_reset_level, pending)
 * with pending None or (counter, target, ctrl), as DriveNode._pending. */
static PyObject *DriveBank_state(DriveBank *self, PyObject *args)
{
    int j;
    if (!PyArg_ParseTuple(args, "i", &j) || drive_index(self, j) < 0) {
        return NULL;
    }
    Drive *d = &self->drive[j];
    PyObject *pending;
    if (d->pending) {
        pending = Py_BuildValue("(idi)", d->pending_counter, d->pending_target_rad, d->pending_ctrl);
    } else {
        pending = Py_NewRef(Py_None);
    }
    if (pending == NULL) {
        return NULL;
    }
    return Py_BuildValue("(dddddlilON)", d->position_rad, d->velocity_rad_s, d->acceleration_rad_s2,
                         d->target_rad, d->target_prev_rad, d->fe_count, d->sp_last, d->sp_lost,
                         d->fault_reset_level ? Py_True : Py_False, pending);
}

/* DriveNode._on_setpoints for every drive, from the values of the joints by JointSetpoints index; 0
 * (nothing changed) when a drive's alive counter would not accept the frame as an advance of 1..2 or
 * its control bits are outside SP_Ctrl<n>. */
static int apply_setpoints(DriveBank *self, long counter, const double *target_by_index, const long *ctrl_by_index)
{
    for (int j = 0; j < self->count; j++) {
        int index = self->drive[j].index;
        int delta = (int)((counter - self->drive[j].sp_last) & 0xFF);
        if (delta < 1 || delta > 2 || ctrl_by_index[index] < 0 || ctrl_by_index[index] >= CTRL_VALUES) {
            return 0;
        }
    }
    for (int j = 0; j < self->count; j++) {
        Drive *d = &self->drive[j];
        d->sp_lost += ((counter - d->sp_last) & 0xFF) - 1;
        d->sp_last = (int)counter;
        d->pending = 1;
        d->pending_counter = (int)counter;
        d->pending_target_rad = target_by_index[d->index];
        d->pending_ctrl = (int)ctrl_by_index[d->index];
    }
    return 1;
}

/* setpoints(counter, positions, ctrls) -> bool: apply_setpoints with the values of every joint. */
static PyObject *DriveBank_setpoints(DriveBank *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "setpoints(counter, positions, ctrls)");
        return NULL;
    }
    long counter = PyLong_AsLong(args[0]);
    if (counter == -1 && PyErr_Occurred()) {
        return NULL;
    }
    PyObject *positions = args[1], *ctrls = args[2];
    if (!PyTuple_Check(positions) || !PyTuple_Check(ctrls)) {
        PyErr_SetString(PyExc_TypeError, "setpoints: positions and ctrls must be tuples of every joint");
        return NULL;
    }
    double target[MAX_DRIVES] = {0.0};
    long ctrl[MAX_DRIVES] = {0};
    for (int j = 0; j < self->count; j++) {
        int index = self->drive[j].index;
        if (index >= PyTuple_GET_SIZE(positions) || index >= PyTuple_GET_SIZE(ctrls)) {
            PyErr_SetString(PyExc_IndexError, "setpoints: a banked joint has no position or control bits");
            return NULL;
        }
        target[index] = PyFloat_AsDouble(PyTuple_GET_ITEM(positions, index));
        ctrl[index] = PyLong_AsLong(PyTuple_GET_ITEM(ctrls, index));
        if (PyErr_Occurred()) {
            return NULL;
        }
    }
    return PyBool_FromLong(apply_setpoints(self, counter, target, ctrl));
}

/* layout_setpoints(length, crc_start, crc_stop, crc_seed, fields, positions, ctrls, counter): the
 * JointSetpoints layout; fields: every signal as (start, length, signed, scaled, scale, offset, lo, hi);
 * positions, ctrls: per joint the index of its SP_J<n> and SP_Ctrl<n> in fields; counter: SP_Counter's. */
static PyObject *DriveBank_layout_setpoints(DriveBank *self, PyObject *args)
{
    Py_ssize_t length, crc_start, crc_stop;
    unsigned int crc_seed;
    int counter;
    PyObject *fields, *positions, *ctrls;
    if (!PyArg_ParseTuple(args, "nnnIO!O!O!i", &length, &crc_start, &crc_stop, &crc_seed, &PyTuple_Type, &fields,
                          &PyTuple_Type, &positions, &PyTuple_Type, &ctrls, &counter)) {
        return NULL;
    }
    self->sp_ready = 0;
    if (parse_layout(&self->sp_layout, length, crc_start, crc_stop, crc_seed, fields) < 0) {
        return NULL;
    }
    int n_fields = self->sp_layout.fields;
    Py_ssize_t joints = PyTuple_GET_SIZE(positions);
    if (joints < 1 || joints > MAX_DRIVES || PyTuple_GET_SIZE(ctrls) != joints || counter < 0 || counter >= n_fields) {
        PyErr_SetString(PyExc_ValueError, "layout_setpoints: inconsistent layout");
        return NULL;
    }
    self->sp_joints = (int)joints;
    if (parse_indices(positions, self->sp_position, (int)joints, n_fields, "signal index") < 0
            || parse_indices(ctrls, self->sp_ctrl, (int)joints, n_fields, "signal index") < 0) {
        return NULL;
    }
    for (int j = 0; j < self->count; j++) {
        if (self->drive[j].index >= joints) {
            PyErr_SetString(PyExc_ValueError, "layout_setpoints: a banked joint has no setpoint");
            return NULL;
        }
    }
    self->sp_counter = counter;
    self->sp_ready = 1;
    Py_RETURN_NONE;
}

/* setpoints_payload(data) -> bool: setpoints() of a JointSetpoints payload that has the message's
 * length and CRC and every signal within its range; False (nothing changed) otherwise. */
static PyObject *DriveBank_setpoints_payload(DriveBank *self, PyObject *arg)
{
    if (!self->sp_ready) {
        PyErr_SetString(PyExc_RuntimeError, "setpoints_payload: no layout_setpoints yet");
        return NULL;
    }
    Py_buffer view;
    if (PyObject_GetBuffer(arg, &view, PyBUF_SIMPLE) < 0) {
        return NULL;
    }
    double value[MAX_SIGNALS];
    int64_t raw[MAX_SIGNALS];
    int ok = decode_payload(&self->sp_layout, view.buf, view.len, value, raw);
    PyBuffer_Release(&view);
    if (!ok) {
        Py_RETURN_FALSE;
    }
    double target[MAX_DRIVES];
    long ctrl[MAX_DRIVES];
    for (int j = 0; j < self->sp_joints; j++) {
        target[j] = value[self->sp_position[j]];
        ctrl[j] = (long)raw[self->sp_ctrl[j]];
    }
    return PyBool_FromLong(apply_setpoints(self, (long)raw[self->sp_counter], target, ctrl));
}

/* sync(counter) -> tuple of DriveFeedback payloads (bytes), or None (nothing changed) when a drive
 * leaves the steady state at this SYNC. */
static PyObject *DriveBank_sync(DriveBank *self, PyObject *arg)
{
    long counter = PyLong_AsLong(arg);
    if (counter == -1 && PyErr_Occurred()) {
        return NULL;
    }
    long fe_next[MAX_DRIVES];
    for (int j = 0; j < self->count; j++) {
        const Drive *d = &self->drive[j];
        if (!d->pending || d->pending_counter != counter || !self->keep_enabled[d->pending_ctrl]) {
            Py_RETURN_NONE;     /* a missed setpoint or a state change: the Python drive decides */
        }
        double target = d->pending_target_rad;
        if (!(self->position_min <= target && target <= self->position_max)) {
            Py_RETURN_NONE;     /* POSITION_LIMIT fault */
        }
        if (fabs(target - d->target_prev_rad) > self->jump_max) {
            Py_RETURN_NONE;     /* VELOCITY_LIMIT fault */
        }
        double error = target - d->position_rad;
        fe_next[j] = fabs(error) > self->fe_window ? d->fe_count + 1 : 0;
        if (fe_next[j] >= self->fe_cycles) {
            Py_RETURN_NONE;     /* FOLLOWING_ERROR fault */
        }
        if (!(self->pos_lo <= d->position_rad && d->position_rad <= self->pos_hi)) {
            Py_RETURN_NONE;     /* outside DF<n>_ActualPos's DBC range: the Python drive saturates and faults */
        }
    }
    PyObject *payloads = PyTuple_New(self->count);
    if (payloads == NULL) {
        return NULL;
    }
    for (int j = 0; j < self->count; j++) {
        Drive *d = &self->drive[j];
        /* _latch */
        d->pending = 0;
        d->target_rad = d->pending_target_rad;
        d->fault_reset_level = (d->pending_ctrl & self->fault_reset_bit) != 0;
        /* _check */
        d->fe_count = fe_next[j];
        /* _answer: statusword(), then the frame */
        double position = d->position_rad;
        long word = self->word_enabled;
        if (d->fe_count) {
            word |= self->word_fe;
        }
        if (fabs(d->target_rad - position) <= self->target_window) {
            word |= self->word_target_reached;
        }
        double error = d->target_rad - position;
        if (self->fe_sat_lo > error) {   /* min(max(error, low), high), as Python evaluates it */
            error = self->fe_sat_lo;
        }
        if (self->fe_sat_hi < error) {
            error = self->fe_sat_hi;
        }
        if (!(self->fe_lo <= error && error <= self->fe_hi)) {
            Py_DECREF(payloads);        /* not reached: the saturation is inside the field range */
            PyErr_SetString(PyExc_AssertionError, "DriveBank: saturated error outside its field");
            return NULL;
        }
        uint64_t pos_raw = raw_field(position, self->pos_offset, self->pos_scale, 0xFFFFFFFFu);
        uint64_t fe_raw = raw_field(error, self->fe_offset, self->fe_scale, 0xFFu);
        unsigned char data[DF_LENGTH] = {
            (unsigned char)pos_raw, (unsigned char)(pos_raw >> 8), (unsigned char)(pos_raw >> 16),
            (unsigned char)(pos_raw >> 24), (unsigned char)word, (unsigned char)(word >> 8),
            (unsigned char)counter, (unsigned char)fe_raw};
        PyObject *payload = PyBytes_FromStringAndSize((const char *)data, DF_LENGTH);
        if (payload == NULL) {
            Py_DECREF(payloads);
            return NULL;
        }
        PyTuple_SET_ITEM(payloads, j, payload);
        /* _step */
        double target = d->target_rad;
        servo_step(self, d, target, (target - d->target_prev_rad) / self->cycle_s);
        d->target_prev_rad = target;
    }
    return payloads;
}

static PyMethodDef DriveBank_methods[] = {
    {"load", (PyCFunction)DriveBank_load, METH_VARARGS,
     "load(j, (p, v, a, target, target_prev, fe_count, sp_last, fault_reset_level))"},
    {"state", (PyCFunction)DriveBank_state, METH_VARARGS,
     "state(j) -> (p, v, a, target, target_prev, fe_count, sp_last, sp_lost, fault_reset_level, pending)"},
    {"setpoints", (PyCFunction)(void (*)(void))DriveBank_setpoints, METH_FASTCALL,
     "setpoints(counter, positions, ctrls) -> bool"},
    {"layout_setpoints", (PyCFunction)DriveBank_layout_setpoints, METH_VARARGS,
     "layout_setpoints(length, crc_start, crc_stop, crc_seed, fields, positions, ctrls, counter)"},
    {"setpoints_payload", (PyCFunction)DriveBank_setpoints_payload, METH_O, "setpoints_payload(data) -> bool"},
    {"sync", (PyCFunction)DriveBank_sync, METH_O, "sync(counter) -> tuple of payloads, or None"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject DriveBankType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "canbus.nodes._drive_bank.DriveBank",
    .tp_basicsize = sizeof(DriveBank),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The steady-state cyclic work of N emulated drives (see canbus/nodes/bank.py).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)DriveBank_init,
    .tp_methods = DriveBank_methods,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "canbus.nodes._drive_bank", "C fast path of the banked drives.", -1, NULL,
};

PyMODINIT_FUNC PyInit__drive_bank(void)
{
    make_crc_table();
    if (PyType_Ready(&DriveBankType) < 0) {
        return NULL;
    }
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) {
        return NULL;
    }
    if (PyModule_AddObjectRef(m, "DriveBank", (PyObject *)&DriveBankType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
