/* fastcall.c: a small CPython extension for the one-state calls from Python (Plant.rhs,
 * Plant.jacobian, CompiledLaw.step), compiled at first use with the generated C like the runtime
 * library (twip_codegen/model/native.py: fast_extension).  A ctypes call costs about 3 us of argument
 * conversion, more than the model (about 0.2 us); here the arrays arrive through the buffer
 * protocol, no copies, and the GIL is held for the call (it is shorter than releasing the GIL).
 * The robot's prepared constants (TWIP_N_PREPARED doubles, twip_prepare) and the controller are
 * passed by address (ints), kept by the Python objects that own them.  Every array is checked: float64, C-contiguous, the exact length;
 * outputs writable. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>
#include "twip.h"

typedef struct { Py_buffer view; int held; } buffer;

/* A float64 C-contiguous buffer of exactly n doubles (writable if asked), or an exception. */
static int get(PyObject *obj, buffer *b, Py_ssize_t n, int writable, const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, flags) != 0) return -1;
    b->held = 1;
    if (b->view.itemsize != 8 || !b->view.format || strcmp(b->view.format, "d") != 0 ||
        b->view.len != n * 8) {
        PyErr_Format(PyExc_ValueError, "%s must be %zd float64 values", name, n);
        return -1;
    }
    return 0;
}

static void release(buffer *b, int n) {
    int i;
    for (i = 0; i < n; ++i) if (b[i].held) PyBuffer_Release(&b[i].view);
}

static void *address(PyObject *obj) {
    void *p = PyLong_AsVoidPtr(obj);
    if (!p && !PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "null address");
    return p;
}

static void prepared_at(PyObject *obj, twip_prepared *q, int *ok) {
    const double *c = address(obj);
    *ok = c != NULL;
    if (c) memcpy(q->c, c, sizeof q->c);
}

/* dynamics(prepared_address, x, u, d or None, out) */
static PyObject *dynamics(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    static const double zero[3] = {0, 0, 0};
    buffer b[4] = {{{0}, 0}};
    twip_prepared q;
    int ok;
    (void)self;
    if (nargs != 5) { PyErr_SetString(PyExc_TypeError, "dynamics takes 5 arguments"); return NULL; }
    prepared_at(args[0], &q, &ok);
    if (!ok) return NULL;
    if (get(args[1], &b[0], 6, 0, "x") || get(args[2], &b[1], 2, 0, "u") ||
        (args[3] != Py_None && get(args[3], &b[2], 3, 0, "d")) || get(args[4], &b[3], 6, 1, "out")) {
        release(b, 4);
        return NULL;
    }
    twip_dynamics_prepared(&q, b[0].view.buf, b[1].view.buf, b[2].held ? b[2].view.buf : zero, b[3].view.buf);
    release(b, 4);
    Py_RETURN_NONE;
}

/* jacobian(prepared_address, x, u, d or None, dfdx (36), dfdu (12)) */
static PyObject *jacobian(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    static const double zero[3] = {0, 0, 0};
    buffer b[5] = {{{0}, 0}};
    twip_prepared q;
    int ok;
    (void)self;
    if (nargs != 6) { PyErr_SetString(PyExc_TypeError, "jacobian takes 6 arguments"); return NULL; }
    prepared_at(args[0], &q, &ok);
    if (!ok) return NULL;
    if (get(args[1], &b[0], 6, 0, "x") || get(args[2], &b[1], 2, 0, "u") ||
        (args[3] != Py_None && get(args[3], &b[2], 3, 0, "d")) ||
        get(args[4], &b[3], 36, 1, "dfdx") || get(args[5], &b[4], 12, 1, "dfdu")) {
        release(b, 5);
        return NULL;
    }
    twip_dynamics_jacobian_prepared(&q, b[0].view.buf, b[1].view.buf, b[2].held ? b[2].view.buf : zero,
                                    (double (*)[6])b[3].view.buf, (double (*)[2])b[4].view.buf);
    release(b, 5);
    Py_RETURN_NONE;
}

/* control(controller_address, state_address, x, u (2), sigma (2)) -> status */
static PyObject *control(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    buffer b[3] = {{{0}, 0}};
    const twip_controller *c;
    twip_controller_state *s;
    int status;
    (void)self;
    if (nargs != 5) { PyErr_SetString(PyExc_TypeError, "control takes 5 arguments"); return NULL; }
    if (!(c = address(args[0])) || !(s = address(args[1]))) return NULL;
    if (get(args[2], &b[0], 6, 0, "x") || get(args[3], &b[1], 2, 1, "u") ||
        get(args[4], &b[2], 2, 1, "sigma")) {
        release(b, 3);
        return NULL;
    }
    status = twip_control(c, s, b[0].view.buf, b[1].view.buf, b[2].view.buf);
    release(b, 3);
    return PyLong_FromLong(status);
}

static PyMethodDef methods[] = {
    {"dynamics", (PyCFunction)(void (*)(void))dynamics, METH_FASTCALL, "x_dot of one state"},
    {"jacobian", (PyCFunction)(void (*)(void))jacobian, METH_FASTCALL, "df/dx, df/du of one state"},
    {"control", (PyCFunction)(void (*)(void))control, METH_FASTCALL, "one control call"},
    {NULL, NULL, 0, NULL}
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_twip_fastcall", NULL, -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__twip_fastcall(void) { return PyModule_Create(&module); }
