#include "python_embed.h"

#include <dlfcn.h>
#include <cstdlib>
#include <mutex>

#ifndef MLF_DEFAULT_PYTHON
#define MLF_DEFAULT_PYTHON ""
#endif

namespace mlf {

std::string fetchPythonError()
{
    PyObject *type = nullptr, *value = nullptr, *tb = nullptr;
    PyErr_Fetch(&type, &value, &tb);
    if (!type)
        return "unknown Python error";
    PyErr_NormalizeException(&type, &value, &tb);
    std::string msg;
    PyObject *s = value ? PyObject_Str(value) : nullptr;
    PyObject *n = PyObject_GetAttrString(type, "__name__");
    if (n && PyUnicode_Check(n))
        msg = PyUnicode_AsUTF8(n);
    if (s && PyUnicode_Check(s)) {
        const char *t = PyUnicode_AsUTF8(s);
        if (t && *t)
            msg += std::string(": ") + t;
    }
    Py_XDECREF(s);
    Py_XDECREF(n);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    PyErr_Clear();
    return msg.empty() ? "unknown Python error" : msg;
}

static std::mutex startMutex;
static bool started = false;
static std::string startError;

static bool startInterpreter(std::string &error)
{
    // Make libpython's symbols global: MeshLab loads plugins with RTLD_LOCAL,
    // and numpy's extension modules resolve Py* symbols from the global scope.
    Dl_info info;
    if (dladdr(reinterpret_cast<void *>(&Py_IsInitialized), &info) && info.dli_fname)
        dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL);

    // pymeshlab must never be imported inside MeshLab (symbol clash).
    setenv("MESHLAB_FILTERS_NO_PYMESHLAB", "1", 1);

    const char *env = getenv("MESHLAB_FILTERS_PYTHON");
    std::string python = (env && *env) ? env : MLF_DEFAULT_PYTHON;

    PyConfig config;
    PyConfig_InitPythonConfig(&config);
    config.install_signal_handlers = 0;  // the host owns SIGINT
    config.parse_argv = 0;
    PyStatus status;
    if (!python.empty()) {
        // The interpreter of a virtual environment: getpath reads its pyvenv.cfg,
        // so the venv's site-packages (numpy, scipy, meshlab_filters) are on sys.path.
        status = PyConfig_SetBytesString(&config, &config.program_name, python.c_str());
        if (PyStatus_Exception(status)) {
            PyConfig_Clear(&config);
            error = std::string("cannot set the Python program name: ") + (status.err_msg ? status.err_msg : "");
            return false;
        }
    }
    status = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (PyStatus_Exception(status)) {
        error = std::string("Python did not start (") + (status.func ? status.func : "") + "): " +
                (status.err_msg ? status.err_msg : "") +
                "; set MESHLAB_FILTERS_PYTHON to the python of the environment where meshlab_filters is installed";
        return false;
    }
    PyEval_SaveThread();  // release the GIL; every call takes it with PyGILState_Ensure
    return true;
}

bool ensurePython(std::string &error)
{
    std::lock_guard<std::mutex> lock(startMutex);
    if (!started) {
        if (!Py_IsInitialized()) {
            if (!startInterpreter(startError)) {
                error = startError;
                return false;
            }
        }
        started = true;
        GIL gil;
        Ref mod(PyImport_ImportModule("meshlab_filters.meshlab.plugin_bridge"));
        if (!mod) {
            startError = "cannot import meshlab_filters.meshlab.plugin_bridge: " + fetchPythonError() +
                         " (is meshlab_filters installed in the Python that MeshLab starts? "
                         "set MESHLAB_FILTERS_PYTHON or PYTHONPATH)";
        }
    }
    error = startError;
    return startError.empty();
}

}  // namespace mlf
