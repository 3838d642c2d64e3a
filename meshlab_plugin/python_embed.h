// Embedding CPython inside MeshLab for the meshlab_filters bridge plugin.
//
// Reuses a running interpreter (the plugin loaded by pymeshlab); otherwise
// starts one with Py_InitializeFromConfig (a start-up failure becomes an
// error message, never an abort of MeshLab), promotes libpython to
// RTLD_GLOBAL (numpy's extension modules need its symbols) and releases the
// GIL. Every call from MeshLab takes the GIL with PyGILState_Ensure.
#pragma once

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <string>

namespace mlf {

// Start (or join) the interpreter; false with a message when Python cannot start
// or meshlab_filters cannot be imported. Safe to call repeatedly.
bool ensurePython(std::string &error);

// The text of the pending Python exception (cleared); requires the GIL.
std::string fetchPythonError();

class GIL {
public:
    GIL() : state(PyGILState_Ensure()) {}
    ~GIL() { PyGILState_Release(state); }
    GIL(const GIL &) = delete;
    GIL &operator=(const GIL &) = delete;
private:
    PyGILState_STATE state;
};

// A strong reference, released when it goes out of scope (GIL held).
class Ref {
public:
    Ref(PyObject *o = nullptr) : p(o) {}
    ~Ref() { Py_XDECREF(p); }
    Ref(const Ref &) = delete;
    Ref &operator=(const Ref &) = delete;
    Ref(Ref &&o) noexcept : p(o.p) { o.p = nullptr; }
    PyObject *get() const { return p; }
    PyObject *release() { PyObject *q = p; p = nullptr; return q; }
    explicit operator bool() const { return p != nullptr; }
private:
    PyObject *p;
};

}  // namespace mlf
