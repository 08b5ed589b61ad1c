/* C fast path of the per-tick IK: nearest.nearest_closed_form over a ClosedFormSolver.
 *
 * The same floating-point operations in the same order as the Python reference
 * (closed_form.py, nearest.py, angles.py), so that the chosen branch, the six
 * results and the "no branch in the limits" cases are identical bit for bit:
 * - built with -O2 -ffp-contract=off -fno-fast-math (no fused multiply-add),
 *   and -fno-builtin-sin/-cos (no sincos merging, no sin(-x) -> -sin(x)),
 *   so every sin, cos, acos, atan2 is the libm call CPython's math module makes;
 * - math.atan2's special cases are CPython's (m_atan2); math.hypot is called
 *   itself (CPython's own algorithm, not libm's hypot);
 * - Python's round() is half to even: nearbyint in the default rounding mode,
 *   and a NaN or infinite angle raises the ValueError / OverflowError round()
 *   raises there.
 * tests/test_kin_nearest_core.py compares it with the Python reference.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stddef.h>

#ifdef __FAST_MATH__
#error "-ffast-math breaks the bit-for-bit equality with the Python reference"
#endif

#define PI 3.141592653589793  /* math.pi */
#define TWO_PI (2.0 * PI)      /* angles.TWO_PI (exact doubling) */
#define HALF_INV_PI (0.5 / PI) /* angles.HALF_INV_PI (folded with IEEE rounding, as Python computes it) */
#define SINGULAR_RADIUS 1e-12  /* closed_form.SINGULAR_RADIUS */
#define REACH_SLACK 1e-9       /* closed_form.REACH_SLACK */

/* ------------------------------------------------------ CPython's math module */

/* mathmodule.c m_atan2 (3.11): C99 Annex F values for infinities and zeros, NaN for NaN. */
static double python_atan2(double y, double x)
{
    if (isnan(x) || isnan(y)) {
        return NAN;
    }
    if (isinf(y)) {
        if (isinf(x)) {
            return copysign(copysign(1., x) == 1. ? 0.25 * PI : 0.75 * PI, y);
        }
        return copysign(0.5 * PI, y);
    }
    if (isinf(x) || y == 0.) {
        return copysign(copysign(1., x) == 1. ? 0. : PI, y);
    }
    return atan2(y, x);
}

/* math.hypot itself, called through the interpreter: CPython computes it with its own
 * algorithm (not libm's hypot, which differs in the last bit on ~0.1% of inputs), and it
 * runs at most three times per call, so the call costs little and is exact by construction. */
static PyObject *math_hypot; /* set by the module init */

/* 0 with *out = math.hypot(a, b), or -1 with an exception set. */
static int python_hypot(double a, double b, double *out)
{
    PyObject *args[2], *result;
    args[0] = PyFloat_FromDouble(a);
    args[1] = PyFloat_FromDouble(b);
    result = args[0] != NULL && args[1] != NULL ? PyObject_Vectorcall(math_hypot, args, 2, NULL) : NULL;
    Py_XDECREF(args[0]);
    Py_XDECREF(args[1]);
    if (result == NULL) {
        return -1;
    }
    *out = PyFloat_AsDouble(result);
    Py_DECREF(result);
    return *out == -1.0 && PyErr_Occurred() ? -1 : 0;
}

/* ------------------------------------------------------------- angles.py */

/* angles.wrap_float outside its no-op case (the callers test -pi < x <= pi first):
 * 0 with *out, or -1 with round()'s exception for a NaN or infinite angle. */
static int wrap_float(double x, double *out)
{
    double y;
    if (isnan(x)) {
        PyErr_SetString(PyExc_ValueError, "cannot convert float NaN to integer");
        return -1;
    }
    if (isinf(x)) {
        PyErr_SetString(PyExc_OverflowError, "cannot convert float infinity to integer");
        return -1;
    }
    /* nearbyint may give -0.0 where round() gives the int 0; x is nonzero here, so x - 0 is x either way */
    y = x - TWO_PI * nearbyint(x * HALF_INV_PI);
    *out = y <= -PI ? y + TWO_PI : y;
    return 0;
}

/* --------------------------------------------------------- closed_form.py */

typedef struct {
    double theta_offset, sign, lo, hi; /* DHRobot._joint_maps: one joint */
} JointMap;

typedef struct {
    PyObject_HEAD
    double a1, a2, a6, d1, d6;
    double ca[6], sa[6]; /* cos, sin of the twists α1 … α6 */
    double h, rho3, phi3, a2_sq, rho3_sq, two_a2_rho3, sign5;
    JointMap joints[6];
} NearestCore;

typedef struct {
    double px, py, pz; /* wrist centre (m), base frame */
    double x6[3], z5[3];
} Target;

/* closed_form._clip_unit: NaN gives 1.0. */
static double clip_unit(double x)
{
    x = x < 1.0 ? x : 1.0;
    return x > -1.0 ? x : -1.0;
}

/* closed_form._solve_trig_scalar: 1 with roots (x_plus, x_minus), 0 without a root, -1 on error. */
static int solve_trig(double a, double b, double c, double ref, double roots[2])
{
    double r, ratio, phi, delta;
    if (python_hypot(a, b, &r) < 0) {
        return -1;
    }
    if (r < SINGULAR_RADIUS) {
        if (fabs(c) < SINGULAR_RADIUS) {
            roots[0] = roots[1] = ref;
            return 1;
        }
        return 0;
    }
    ratio = c / r;
    if (fabs(ratio) > 1.0 + REACH_SLACK) {
        return 0;
    }
    phi = python_atan2(b, a);
    delta = acos(clip_unit(ratio));
    roots[0] = phi + delta;
    roots[1] = phi - delta;
    return 1;
}

/* ClosedFormSolver.target */
static void target(const NearestCore *k, const double rows[3][4], Target *t)
{
    double sa5 = k->sa[5], ca5 = k->ca[5];
    double zx = rows[0][1] * sa5 + rows[0][2] * ca5;
    double zy = rows[1][1] * sa5 + rows[1][2] * ca5;
    double zz = rows[2][1] * sa5 + rows[2][2] * ca5;
    t->px = rows[0][3] - k->a6 * rows[0][0] - k->d6 * zx;
    t->py = rows[1][3] - k->a6 * rows[1][0] - k->d6 * zy;
    t->pz = rows[2][3] - k->a6 * rows[2][0] - k->d6 * zz;
    t->x6[0] = rows[0][0];
    t->x6[1] = rows[1][0];
    t->x6[2] = rows[2][0];
    t->z5[0] = zx;
    t->z5[1] = zy;
    t->z5[2] = zz;
}

/* ClosedFormSolver.shoulder_roots */
static int shoulder_roots(const NearestCore *k, const Target *t, double ref1, double roots[2])
{
    return solve_trig(-k->sa[0] * t->py, k->sa[0] * t->px, k->h - k->ca[0] * (t->pz - k->d1), ref1, roots);
}

/* ClosedFormSolver.elbow_roots: 1 with ((θ2, θ3) elbow +, (θ2, θ3) elbow −), 0 out of reach.
 * Every angle given to sin/cos here and below has passed dh_step, so it is finite
 * (math.sin/cos would raise for an infinity, libm returns NaN). */
static int elbow_roots(const NearestCore *k, const Target *t, double th1, double out[2][2])
{
    double c1 = cos(th1), s1 = sin(th1);
    double u = c1 * t->px + s1 * t->py - k->a1;
    double v = k->ca[0] * (c1 * t->py - s1 * t->px) + k->sa[0] * (t->pz - k->d1);
    double cos_e = (u * u + v * v - k->a2_sq - k->rho3_sq) / k->two_a2_rho3;
    double elbow, to_wrist;
    if (fabs(cos_e) > 1.0 + REACH_SLACK) {
        return 0;
    }
    elbow = acos(clip_unit(cos_e));
    to_wrist = python_atan2(v, u);
    out[0][0] = to_wrist - python_atan2(k->rho3 * sin(elbow), k->a2 + k->rho3 * cos(elbow));
    out[0][1] = elbow - k->phi3;
    out[1][0] = to_wrist - python_atan2(k->rho3 * sin(-elbow), k->a2 + k->rho3 * cos(-elbow));
    out[1][1] = -elbow - k->phi3;
    return 1;
}

/* ClosedFormSolver.wrist_axes: m = R03ᵀ·z5, n = R03ᵀ·x6. */
static void wrist_axes(const NearestCore *k, const Target *t, double th1, double th2, double th3,
                       double m[3], double n[3])
{
    double th[3] = {th1, th2, th3};
    double mx = t->z5[0], my = t->z5[1], mz = t->z5[2];
    double nx = t->x6[0], ny = t->x6[1], nz = t->x6[2];
    int i;
    for (i = 0; i < 3; i++) {
        double c = cos(th[i]), s = sin(th[i]), ca = k->ca[i], sa = k->sa[i];
        double mx1 = c * mx + s * my, my1 = c * my - s * mx; /* Rz(−θ) */
        double nx1 = c * nx + s * ny, ny1 = c * ny - s * nx;
        mx = mx1;
        nx = nx1;
        my = ca * my1 + sa * mz; /* Rx(−α) */
        mz = ca * mz - sa * my1;
        ny = ca * ny1 + sa * nz;
        nz = ca * nz - sa * ny1;
    }
    m[0] = mx;
    m[1] = my;
    m[2] = mz;
    n[0] = nx;
    n[1] = ny;
    n[2] = nz;
}

/* ClosedFormSolver.wrist_roots */
static int wrist_roots(const NearestCore *k, const double m[3], double ref4, double roots[2])
{
    double sa3 = k->sa[3];
    return solve_trig(-sa3 * m[1], sa3 * m[0], k->ca[4] - k->ca[3] * m[2], ref4, roots);
}

/* ClosedFormSolver.wrist_rest: (θ5, θ6) for θ4. */
static void wrist_rest(const NearestCore *k, const double m[3], const double n[3], double th4,
                       double *th5, double *th6)
{
    double ca3 = k->ca[3], sa3 = k->sa[3], ca4 = k->ca[4], sa4 = k->sa[4];
    double c4 = cos(th4), s4 = sin(th4);
    double wx = c4 * m[0] + s4 * m[1];
    double wy = ca3 * (c4 * m[1] - s4 * m[0]) + sa3 * m[2];
    double n1x, n1y, n2y, n2z, c5, s5, n3x, n3y;
    *th5 = python_atan2(k->sign5 * wx, -k->sign5 * wy);
    n1x = c4 * n[0] + s4 * n[1];
    n1y = c4 * n[1] - s4 * n[0];
    n2y = ca3 * n1y + sa3 * n[2];
    n2z = ca3 * n[2] - sa3 * n1y;
    c5 = cos(*th5); /* θ5 is finite or NaN, never infinite */
    s5 = sin(*th5);
    n3x = c5 * n1x + s5 * n2y;
    n3y = c5 * n2y - s5 * n1x;
    *th6 = python_atan2(ca4 * n3y + sa4 * n2z, n3x);
}

/* ------------------------------------------------------------- nearest.py */

/* A node of the branch tree: (total, branch index, θ, q) of _roots_children,
 * or (total, branch index, θ2, θ3, q2, q3) of _elbow_child. */
typedef struct {
    double total;
    int index;
    double theta[2], q[2];
} Child;

/* nearest._dh_step: 1 with the representative and the new total, 0 outside the
 * limits, -1 with round()'s exception (NaN or infinite angle). */
static int dh_step(double theta, const JointMap *j, double r, double total, double *rep_out, double *total_out)
{
    double q = j->sign * (theta - j->theta_offset), y, rep, dist;
    if (!(-PI < q && q <= PI) && wrap_float(q, &q) < 0) {
        return -1;
    }
    y = q - r;
    if (!(-PI < y && y <= PI) && wrap_float(y, &y) < 0) {
        return -1;
    }
    rep = r + y;
    if (rep < j->lo) {
        rep += TWO_PI;
    }
    else if (rep > j->hi) {
        rep -= TWO_PI;
    }
    if (!(j->lo <= rep && rep <= j->hi)) {
        return 0;
    }
    dist = fabs(rep - r);
    *rep_out = rep;
    *total_out = total + dist * dist;
    return 1;
}

/* nearest._nearest_first: the children that exist (NULL: none), smaller total
 * first, a first on equal totals; returns how many. */
static int nearest_first(const Child *a, const Child *b, Child out[2])
{
    if (a == NULL) {
        if (b == NULL) {
            return 0;
        }
        out[0] = *b;
        return 1;
    }
    if (b == NULL) {
        out[0] = *a;
        return 1;
    }
    if (b->total < a->total) {
        out[0] = *b;
        out[1] = *a;
    }
    else {
        out[0] = *a;
        out[1] = *b;
    }
    return 2;
}

/* nearest._roots_children: how many in-limit children (0–2, nearest first), or -1 on error. */
static int roots_children(const double roots[2], const JointMap *j, double r, double total, int index,
                          int stride, Child out[2])
{
    Child a = {0.0, index, {roots[0], 0.0}, {0.0, 0.0}};
    Child b = {0.0, index + stride, {roots[1], 0.0}, {0.0, 0.0}};
    int has_a = dh_step(roots[0], j, r, total, &a.q[0], &a.total), has_b;
    if (has_a < 0) {
        return -1;
    }
    has_b = dh_step(roots[1], j, r, total, &b.q[0], &b.total);
    if (has_b < 0) {
        return -1;
    }
    return nearest_first(has_a ? &a : NULL, has_b ? &b : NULL, out);
}

/* nearest._elbow_child: 1 with *child, 0 outside the limits, -1 on error. */
static int elbow_child(const double angles[2], const JointMap *j2, const JointMap *j3, double r2, double r3,
                       double total, int index, Child *child)
{
    double total2;
    int ok = dh_step(angles[0], j2, r2, total, &child->q[0], &total2);
    if (ok <= 0) {
        return ok;
    }
    ok = dh_step(angles[1], j3, r3, total2, &child->q[1], &child->total);
    if (ok <= 0) {
        return ok;
    }
    child->index = index;
    child->theta[0] = angles[0];
    child->theta[1] = angles[1];
    return 1;
}

/* nearest.nearest_closed_form: 1 with best[6], 0 if no branch lies in the limits, -1 on error.
 * Subtrees are visited nearest first and skipped once their partial total
 * exceeds the best total; equal totals go to the lower branch index. */
static int nearest_closed_form(const NearestCore *k, const double rows[3][4], const double q_ref[6],
                               double best[6])
{
    const JointMap *j = k->joints;
    double roots1[2], best_total = INFINITY;
    int best_index = 8, found = 0, n1, i1;
    Child shoulders[2];
    Target t;

    target(k, rows, &t);
    n1 = shoulder_roots(k, &t, j[0].theta_offset + j[0].sign * q_ref[0], roots1);
    if (n1 <= 0) {
        return n1;
    }
    n1 = roots_children(roots1, &j[0], q_ref[0], 0.0, 0, 4, shoulders);
    if (n1 < 0) {
        return -1;
    }
    for (i1 = 0; i1 < n1; i1++) {
        const Child *s = &shoulders[i1];
        double elbows[2][2];
        Child elbow0, elbow1, elbow_children[2];
        int has0, has1, n3, i3;
        if (s->total > best_total) {
            break;
        }
        if (!elbow_roots(k, &t, s->theta[0], elbows)) {
            continue;
        }
        has0 = elbow_child(elbows[0], &j[1], &j[2], q_ref[1], q_ref[2], s->total, s->index, &elbow0);
        if (has0 < 0) {
            return -1;
        }
        has1 = elbow_child(elbows[1], &j[1], &j[2], q_ref[1], q_ref[2], s->total, s->index + 2, &elbow1);
        if (has1 < 0) {
            return -1;
        }
        n3 = nearest_first(has0 ? &elbow0 : NULL, has1 ? &elbow1 : NULL, elbow_children);
        for (i3 = 0; i3 < n3; i3++) {
            const Child *e = &elbow_children[i3];
            double m[3], n[3], roots4[2];
            Child wrists[2];
            int n4, i4, has4;
            if (e->total > best_total) {
                break;
            }
            wrist_axes(k, &t, s->theta[0], e->theta[0], e->theta[1], m, n);
            has4 = wrist_roots(k, m, j[3].theta_offset + j[3].sign * q_ref[3], roots4);
            if (has4 < 0) {
                return -1;
            }
            if (!has4) {
                continue;
            }
            n4 = roots_children(roots4, &j[3], q_ref[3], e->total, e->index, 1, wrists);
            if (n4 < 0) {
                return -1;
            }
            for (i4 = 0; i4 < n4; i4++) {
                const Child *w = &wrists[i4];
                double th5, th6, q5, total5, q6, total6;
                int ok;
                if (w->total > best_total) {
                    break;
                }
                wrist_rest(k, m, n, w->theta[0], &th5, &th6);
                ok = dh_step(th5, &j[4], q_ref[4], w->total, &q5, &total5);
                if (ok > 0) {
                    ok = dh_step(th6, &j[5], q_ref[5], total5, &q6, &total6);
                }
                if (ok < 0) {
                    return -1;
                }
                if (ok && (total6 < best_total || (total6 == best_total && w->index < best_index))) {
                    best_total = total6;
                    best_index = w->index;
                    best[0] = s->q[0];
                    best[1] = e->q[0];
                    best[2] = e->q[1];
                    best[3] = w->q[0];
                    best[4] = q5;
                    best[5] = q6;
                    found = 1;
                }
            }
        }
    }
    return found;
}

/* ------------------------------------------------------- argument parsing */

/* The floats of a sequence of exactly n numbers (ints and other numbers converted
 * as float() does); -1 with TypeError / ValueError otherwise. */
static int read_floats(PyObject *seq, Py_ssize_t n, double *out, const char *what)
{
    PyObject *fast = PySequence_Fast(seq, what);
    Py_ssize_t i;
    if (fast == NULL) {
        return -1;
    }
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s: need %zd numbers, got %zd", what, n, PySequence_Fast_GET_SIZE(fast));
        Py_DECREF(fast);
        return -1;
    }
    for (i = 0; i < n; i++) {
        PyObject *item = PySequence_Fast_GET_ITEM(fast, i);
        out[i] = PyFloat_CheckExact(item) ? PyFloat_AS_DOUBLE(item) : PyFloat_AsDouble(item);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

/* The first three rows (4 numbers each) of a 3×4 or 4×4 pose; the fourth row is
 * ignored as by ClosedFormSolver.target. */
static int read_rows(PyObject *rows, double out[3][4])
{
    PyObject *fast = PySequence_Fast(rows, "rows: need a sequence of 3 or 4 rows");
    Py_ssize_t n, i;
    if (fast == NULL) {
        return -1;
    }
    n = PySequence_Fast_GET_SIZE(fast);
    if (n != 3 && n != 4) {
        PyErr_Format(PyExc_ValueError, "rows: need 3 or 4 rows, got %zd", n);
        Py_DECREF(fast);
        return -1;
    }
    for (i = 0; i < 3; i++) {
        if (read_floats(PySequence_Fast_GET_ITEM(fast, i), 4, out[i], "rows: each row") < 0) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static int read_attr_float(PyObject *obj, const char *name, double *out)
{
    PyObject *value = PyObject_GetAttrString(obj, name);
    if (value == NULL) {
        return -1;
    }
    *out = PyFloat_AsDouble(value);
    Py_DECREF(value);
    return *out == -1.0 && PyErr_Occurred() ? -1 : 0;
}

static int read_attr_floats(PyObject *obj, const char *name, Py_ssize_t n, double *out)
{
    PyObject *value = PyObject_GetAttrString(obj, name);
    int status;
    if (value == NULL) {
        return -1;
    }
    status = read_floats(value, n, out, name);
    Py_DECREF(value);
    return status;
}

/* ------------------------------------------------------------ the type */

static PyObject *NearestCore_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    static char *keywords[] = {"solver", "joints", NULL};
    /* ClosedFormSolver attribute -> field of NearestCore */
    static const struct {
        const char *name;
        size_t offset;
    } scalars[] = {
        {"a1", offsetof(NearestCore, a1)},           {"a2", offsetof(NearestCore, a2)},
        {"a6", offsetof(NearestCore, a6)},           {"d1", offsetof(NearestCore, d1)},
        {"d6", offsetof(NearestCore, d6)},           {"h", offsetof(NearestCore, h)},
        {"rho3", offsetof(NearestCore, rho3)},       {"phi3", offsetof(NearestCore, phi3)},
        {"a2_sq", offsetof(NearestCore, a2_sq)},     {"rho3_sq", offsetof(NearestCore, rho3_sq)},
        {"two_a2_rho3", offsetof(NearestCore, two_a2_rho3)}, {"sign5", offsetof(NearestCore, sign5)},
    };
    PyObject *solver, *joints, *joints_fast;
    NearestCore *self;
    size_t i;

    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OO:NearestCore", keywords, &solver, &joints)) {
        return NULL;
    }
    self = (NearestCore *)type->tp_alloc(type, 0);
    if (self == NULL) {
        return NULL;
    }
    for (i = 0; i < sizeof scalars / sizeof scalars[0]; i++) {
        if (read_attr_float(solver, scalars[i].name, (double *)((char *)self + scalars[i].offset)) < 0) {
            goto fail;
        }
    }
    if (read_attr_floats(solver, "ca", 6, self->ca) < 0 || read_attr_floats(solver, "sa", 6, self->sa) < 0) {
        goto fail;
    }
    joints_fast = PySequence_Fast(joints, "joints: need 6 (theta_offset, joint_sign, lo, hi) tuples");
    if (joints_fast == NULL) {
        goto fail;
    }
    if (PySequence_Fast_GET_SIZE(joints_fast) != 6) {
        PyErr_SetString(PyExc_ValueError, "joints: need 6 (theta_offset, joint_sign, lo, hi) tuples");
        Py_DECREF(joints_fast);
        goto fail;
    }
    for (i = 0; i < 6; i++) {
        double values[4];
        if (read_floats(PySequence_Fast_GET_ITEM(joints_fast, i), 4, values, "joints: each joint") < 0) {
            Py_DECREF(joints_fast);
            goto fail;
        }
        self->joints[i] = (JointMap){values[0], values[1], values[2], values[3]};
    }
    Py_DECREF(joints_fast);
    return (PyObject *)self;

fail:
    Py_DECREF(self);
    return NULL;
}

static PyObject *NearestCore_nearest(NearestCore *self, PyObject *const *args, Py_ssize_t nargs)
{
    double rows[3][4], q_ref[6], best[6];
    PyObject *out;
    int found, i;

    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "nearest() takes 2 arguments (rows, q_ref), got %zd", nargs);
        return NULL;
    }
    if (read_rows(args[0], rows) < 0 || read_floats(args[1], 6, q_ref, "q_ref") < 0) {
        return NULL;
    }
    found = nearest_closed_form(self, rows, q_ref, best);
    if (found < 0) {
        return NULL;
    }
    if (!found) {
        Py_RETURN_NONE;
    }
    out = PyList_New(6);
    if (out == NULL) {
        return NULL;
    }
    for (i = 0; i < 6; i++) {
        PyObject *value = PyFloat_FromDouble(best[i]);
        if (value == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyList_SET_ITEM(out, i, value);
    }
    return out;
}

static PyMethodDef NearestCore_methods[] = {
    {"nearest", (PyCFunction)(void (*)(void))NearestCore_nearest, METH_FASTCALL,
     "nearest(rows, q_ref) -> list[float] | None\n\n"
     "nearest.nearest_closed_form(solver, rows, q_ref, joints) bit for bit: the in-limit\n"
     "closed-form solution of a flange pose (3 or 4 rows of 4 floats, metres) nearest q_ref\n"
     "(6 floats, rad), as 6 floats (rad), or None if no branch lies inside the limits.\n"
     "Raises ValueError / OverflowError where the reference's round() does (NaN, infinity)."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject NearestCoreType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "firmware_py.kinematics._nearest_core.NearestCore",
    .tp_basicsize = sizeof(NearestCore),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "NearestCore(solver, joints): the per-tick IK of one arm in C.\n\n"
              "solver: a closed_form.ClosedFormSolver (its constants are copied);\n"
              "joints: DHRobot._joint_maps, 6 (theta_offset, joint_sign, lo, hi).",
    .tp_new = NearestCore_new,
    .tp_methods = NearestCore_methods,
};

/* ----------------------------------------------------------- the module */

static PyMethodDef module_methods[] = {
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef nearest_core_module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "firmware_py.kinematics._nearest_core",
    .m_doc = "C fast path of nearest.nearest_closed_form (the per-tick IK), bit for bit.",
    .m_size = -1,
    .m_methods = module_methods,
};

/* The constants, for the test that they equal closed_form's. */
static int add_float(PyObject *module, const char *name, double value)
{
    PyObject *number = PyFloat_FromDouble(value);
    int status = PyModule_AddObjectRef(module, name, number);
    Py_XDECREF(number);
    return status;
}

PyMODINIT_FUNC PyInit__nearest_core(void)
{
    PyObject *module;
    if (PyType_Ready(&NearestCoreType) < 0) {
        return NULL;
    }
    if (math_hypot == NULL) {
        PyObject *math = PyImport_ImportModule("math");
        if (math == NULL) {
            return NULL;
        }
        math_hypot = PyObject_GetAttrString(math, "hypot"); /* kept for the life of the process */
        Py_DECREF(math);
        if (math_hypot == NULL) {
            return NULL;
        }
    }
    module = PyModule_Create(&nearest_core_module);
    if (module == NULL) {
        return NULL;
    }
    if (PyModule_AddObjectRef(module, "NearestCore", (PyObject *)&NearestCoreType) < 0
        || add_float(module, "SINGULAR_RADIUS", SINGULAR_RADIUS) < 0
        || add_float(module, "REACH_SLACK", REACH_SLACK) < 0) {
        Py_DECREF(module);
        return NULL;
    }
    return module;
}
