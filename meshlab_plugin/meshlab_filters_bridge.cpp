// The generic bridge plugin: see meshlab_filters/meshlab/plugin_bridge.py for the Python side.
// Python.h first: Qt defines a `slots` macro that breaks object.h.
#include "python_embed.h"
#include "meshlab_filters_bridge.h"

#include "bridge_describe.h"
#include "bridge_mesh_io.h"

#include <QJsonDocument>

#include <cstdio>
#include <cstring>
#include <map>
#include <vector>

using namespace mlf;


MeshlabFiltersBridgePlugin::MeshlabFiltersBridgePlugin()
{
    QString err;
    filters = mlf::describeFilters(err);
    startError = err;
    for (int i = 0; i < filters.size(); ++i) {
        typeList << i;
        actionList << new QAction(filters[i].displayName, this);
    }
}

QString MeshlabFiltersBridgePlugin::pluginName() const { return "MeshlabFiltersBridge"; }

QString MeshlabFiltersBridgePlugin::filterName(FilterIDType id) const
{
    return (id >= 0 && id < filters.size()) ? filters[id].displayName : QString();
}

QString MeshlabFiltersBridgePlugin::filterInfo(FilterIDType id) const
{
    return (id >= 0 && id < filters.size()) ? filters[id].description : QString();
}

MeshFilterInterface::FilterClass MeshlabFiltersBridgePlugin::getClass(QAction *a)
{
    int id = ID(a);
    int bits = (id >= 0 && id < filters.size()) ? filters[id].classBits : 0;
    return bits ? FilterClass(bits) : MeshFilterInterface::Quality;  // MeshLab refuses Generic
}

MeshFilterInterface::FILTER_ARITY MeshlabFiltersBridgePlugin::filterArity(QAction *a) const
{
    int id = ID(a);
    return (id >= 0 && id < filters.size() && filters[id].variableArity) ? FIXED : SINGLE_MESH;
}

int MeshlabFiltersBridgePlugin::getPreConditions(QAction *) const { return MeshModel::MM_NONE; }

int MeshlabFiltersBridgePlugin::getRequirements(QAction *) { return MeshModel::MM_NONE; }

int MeshlabFiltersBridgePlugin::postCondition(QAction *) const
{
    return MeshModel::MM_VERTCOORD | MeshModel::MM_VERTNORMAL | MeshModel::MM_FACENORMAL | MeshModel::MM_VERTCOLOR |
           MeshModel::MM_VERTQUALITY | MeshModel::MM_VERTFLAGSELECT | MeshModel::MM_TRANSFMATRIX;
}

void MeshlabFiltersBridgePlugin::initParameterSet(QAction *a, MeshDocument &md, RichParameterList &par)
{
    int id = ID(a);
    if (id < 0 || id >= filters.size())
        return;
    float diag = md.mm() ? float(md.mm()->cm.bbox.Diag()) : 1.0f;
    for (const BridgeParam &p : filters[id].params) {
        const QJsonValue &d = p.defaultValue;
        if (p.type == "bool")
            par.addParam(RichBool(p.name, d.toBool(), p.label, p.description));
        else if (p.type == "int")
            par.addParam(RichInt(p.name, d.toInt(), p.label, p.description));
        else if (p.type == "float")
            par.addParam(RichFloat(p.name, float(d.toDouble()), p.label, p.description));
        else if (p.type == "str")
            par.addParam(RichString(p.name, d.toString(), p.label, p.description));
        else if (p.type == "enum")
            par.addParam(RichEnum(p.name, d.toInt(), p.choices, p.label, p.description));
        else if (p.type == "file_open")
            par.addParam(RichOpenFile(p.name, d.toString(), QStringList() << "*.*", p.label, p.description));
        else if (p.type == "file_save")
            par.addParam(RichSaveFile(p.name, d.toString(), "*", p.label, p.description));
        else if (p.type == "color") {
            QJsonArray c = d.toArray();
            par.addParam(RichColor(p.name, QColor(c.at(0).toInt(), c.at(1).toInt(), c.at(2).toInt(), c.at(3).toInt(255)),
                                   p.label, p.description));
        } else if (p.type == "mesh") {
            MeshModel *m = md.mm();
            int wanted = d.toInt(-1);
            if (wanted >= 0 && md.getMesh(wanted))
                m = md.getMesh(wanted);
            par.addParam(RichMesh(p.name, m, &md, p.label, p.description));
        } else if (p.type == "distance") {
            QJsonObject o = d.toObject();
            double v = o.value("value").toDouble();
            float absolute = o.value("kind").toString() == "percentage" ? float(v / 100.0 * diag) : float(v);
            par.addParam(RichAbsPerc(p.name, absolute, 0.0f, std::max(diag, absolute), p.label, p.description));
        }
    }
}

static QString jsonValueForPython(const BridgeParam &p, const RichParameterList &par)
{
    QJsonValue v;
    if (p.type == "bool") v = par.getBool(p.name);
    else if (p.type == "int") v = par.getInt(p.name);
    else if (p.type == "float") v = double(par.getFloat(p.name));
    else if (p.type == "str") v = par.getString(p.name);
    else if (p.type == "enum") v = par.getEnum(p.name);
    else if (p.type == "file_open") v = par.getOpenFileName(p.name);
    else if (p.type == "file_save") v = par.getSaveFileName(p.name);
    else if (p.type == "color") {
        QColor c = par.getColor(p.name);
        v = QJsonArray{c.red(), c.green(), c.blue(), c.alpha()};
    } else if (p.type == "mesh") {
        MeshModel *m = par.getMesh(p.name);
        v = m ? m->id() : -1;
    } else if (p.type == "distance") {
        v = QJsonObject{{"kind", "absolute"}, {"value", double(par.getAbsPerc(p.name))}};
    }
    return QString::fromUtf8(QJsonDocument(QJsonObject{{"v", v}}).toJson(QJsonDocument::Compact));
}

bool MeshlabFiltersBridgePlugin::applyFilter(QAction *a, MeshDocument &md, const RichParameterList &par,
                                             vcg::CallBackPos *cb)
{
    int id = ID(a);
    if (!startError.isEmpty()) { errorMessage = startError; return false; }
    if (id < 0 || id >= filters.size()) { errorMessage = "bridge: unknown filter"; return false; }
    const BridgeFilter &bf = filters[id];
    if (!md.mm()) { errorMessage = bf.displayName + ": expected a current mesh, found none"; return false; }
    (void)cb;

    QJsonObject params;
    for (const BridgeParam &p : bf.params) {
        QJsonDocument one = QJsonDocument::fromJson(jsonValueForPython(p, par).toUtf8());
        params.insert(p.name, one.object().value("v"));
    }
    QByteArray paramsJson = QJsonDocument(params).toJson(QJsonDocument::Compact);

    GIL gil;
    Ref layers(PyList_New(0));
    for (MeshModel *mm : md.meshList) {
        Ref L(layerToPython(mm));
        PyList_Append(layers.get(), L.get());
    }
    Ref mod(PyImport_ImportModule(BRIDGE_MODULE));
    if (!mod) { errorMessage = QString::fromStdString(fetchPythonError()); return false; }
    Ref out(PyObject_CallMethod(mod.get(), "apply_from_meshlab", "sOis", qUtf8Printable(bf.name), layers.get(),
                                md.mm()->id(), paramsJson.constData()));
    if (!out || !PyDict_Check(out.get())) {
        errorMessage = bf.displayName + ": " + QString::fromStdString(fetchPythonError());
        return false;
    }
    PyObject *ok = PyDict_GetItemString(out.get(), "ok");
    if (!ok || !PyObject_IsTrue(ok)) {
        PyObject *e = PyDict_GetItemString(out.get(), "error");
        PyObject *tb = PyDict_GetItemString(out.get(), "traceback");
        errorMessage = bf.displayName + ": " + (e && PyUnicode_Check(e) ? QString::fromUtf8(PyUnicode_AsUTF8(e)) : "failed");
        if (tb && PyUnicode_Check(tb)) fprintf(stderr, "%s\n", PyUnicode_AsUTF8(tb));
        return false;
    }
    std::map<long, int> pythonToMeshlab;
    PyObject *outLayers = PyDict_GetItemString(out.get(), "layers");
    for (Py_ssize_t i = 0; outLayers && i < PyList_Size(outLayers); ++i) {
        PyObject *L = PyList_GetItem(outLayers, i);
        long pid = PyLong_AsLong(PyDict_GetItemString(L, "id"));
        bool isNew = PyObject_IsTrue(PyDict_GetItemString(L, "new"));
        MeshModel *mm = nullptr;
        if (isNew) {
            PyObject *label = PyDict_GetItemString(L, "label");
            mm = md.addNewMesh("", label && PyUnicode_Check(label) ? QString::fromUtf8(PyUnicode_AsUTF8(label)) : "layer", false);
            pythonToMeshlab[pid] = mm->id();
        } else {
            mm = md.getMesh(int(pid));
        }
        if (!mm) { errorMessage = bf.displayName + ": Python wrote to an unknown layer"; return false; }
        QString err;
        if (!writeBack(L, mm, err)) { errorMessage = bf.displayName + ": " + err; return false; }
    }
    PyObject *deleted = PyDict_GetItemString(out.get(), "deleted");
    for (Py_ssize_t i = 0; deleted && i < PyList_Size(deleted); ++i) {
        MeshModel *mm = md.getMesh(int(PyLong_AsLong(PyList_GetItem(deleted, i))));
        if (mm) md.delMesh(mm);
    }
    PyObject *cur = PyDict_GetItemString(out.get(), "current");
    if (cur) {
        long c = PyLong_AsLong(cur);
        if (pythonToMeshlab.count(c)) c = pythonToMeshlab[c];
        // Only when it changes: the GUI's parameter dialog answers currentMeshChanged by restoring
        // its preview snapshot of the mesh, which would undo what the filter just wrote.
        if (c >= 0 && md.getMesh(int(c)) && md.mm() && md.mm()->id() != int(c)) md.setCurrentMesh(int(c));
    }
    PyObject *res = PyDict_GetItemString(out.get(), "result_json");
    if (res && PyUnicode_Check(res) && PyUnicode_GetLength(res) > 0) {
        std::string text = PyUnicode_AsUTF8(res);
        if (text.size() > 2000) text = text.substr(0, 2000) + "...";
        Log("%s: %s", qUtf8Printable(bf.displayName), text.c_str());
    }
    return true;
}

MESHLAB_PLUGIN_NAME_EXPORTER(MeshlabFiltersBridgePlugin)
