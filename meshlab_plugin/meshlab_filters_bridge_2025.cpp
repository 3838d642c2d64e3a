// The generic bridge plugin, MeshLab 2025.07 API; see meshlab_filters/meshlab/plugin_bridge.py.
// Python.h first: Qt defines a `slots` macro that breaks object.h.
#include "python_embed.h"
#include "meshlab_filters_bridge_2025.h"
#include "bridge_describe.h"
#include "bridge_mesh_io.h"

#include <QJsonDocument>

#include <algorithm>
#include <map>

using namespace mlf;

MeshlabFiltersBridgePlugin::MeshlabFiltersBridgePlugin()
{
    QString err;
    filters = describeFilters(err);
    startError = err;
    for (int i = 0; i < filters.size(); ++i) {
        typeList.push_back(i);
        actionList.push_back(new QAction(filters[i].displayName, this));
    }
}

QString MeshlabFiltersBridgePlugin::pluginName() const { return "MeshlabFiltersBridge"; }

QString MeshlabFiltersBridgePlugin::filterName(ActionIDType id) const
{
    return (id >= 0 && id < filters.size()) ? filters[id].displayName : QString();
}

QString MeshlabFiltersBridgePlugin::pythonFilterName(ActionIDType id) const
{
    return (id >= 0 && id < filters.size()) ? filters[id].name : QString();
}

QString MeshlabFiltersBridgePlugin::filterInfo(ActionIDType id) const
{
    return (id >= 0 && id < filters.size()) ? filters[id].description : QString();
}

FilterPlugin::FilterClass MeshlabFiltersBridgePlugin::getClass(const QAction *a) const
{
    int id = ID(a);
    int bits = (id >= 0 && id < filters.size()) ? filters[id].classBits : 0;
    return bits ? FilterClass(bits) : FilterPlugin::Quality;
}

FilterPlugin::FilterArity MeshlabFiltersBridgePlugin::filterArity(const QAction *a) const
{
    int id = ID(a);
    return (id >= 0 && id < filters.size() && filters[id].variableArity) ? FIXED : SINGLE_MESH;
}

int MeshlabFiltersBridgePlugin::getPreConditions(const QAction *) const { return MeshModel::MM_NONE; }

int MeshlabFiltersBridgePlugin::postCondition(const QAction *) const
{
    return MeshModel::MM_VERTCOORD | MeshModel::MM_VERTNORMAL | MeshModel::MM_FACENORMAL | MeshModel::MM_VERTCOLOR |
           MeshModel::MM_VERTQUALITY | MeshModel::MM_VERTFLAGSELECT | MeshModel::MM_TRANSFMATRIX;
}

RichParameterList MeshlabFiltersBridgePlugin::initParameterList(const QAction *a, const MeshDocument &md)
{
    RichParameterList par;
    int id = ID(a);
    if (id < 0 || id >= filters.size())
        return par;
    Scalarm diag = md.mm() ? md.mm()->cm.bbox.Diag() : Scalarm(1);
    for (const BridgeParam &p : filters[id].params) {
        const QJsonValue &d = p.defaultValue;
        if (p.type == "bool")
            par.addParam(RichBool(p.name, d.toBool(), p.label, p.description));
        else if (p.type == "int")
            par.addParam(RichInt(p.name, d.toInt(), p.label, p.description));
        else if (p.type == "float")
            par.addParam(RichFloat(p.name, Scalarm(d.toDouble()), p.label, p.description));
        else if (p.type == "str")
            par.addParam(RichString(p.name, d.toString(), p.label, p.description));
        else if (p.type == "enum")
            par.addParam(RichEnum(p.name, d.toInt(), p.choices, p.label, p.description));
        else if (p.type == "file_open")
            par.addParam(RichFileOpen(p.name, d.toString(), QStringList() << "*.*", p.label, p.description));
        else if (p.type == "file_save")
            par.addParam(RichFileSave(p.name, d.toString(), "*", p.label, p.description));
        else if (p.type == "color") {
            QJsonArray c = d.toArray();
            par.addParam(RichColor(p.name, QColor(c.at(0).toInt(), c.at(1).toInt(), c.at(2).toInt(), c.at(3).toInt(255)),
                                   p.label, p.description));
        } else if (p.type == "mesh") {
            int wanted = d.toInt(-1);
            unsigned int mid = (wanted >= 0 && md.getMesh(wanted)) ? unsigned(wanted) : (md.mm() ? md.mm()->id() : 0u);
            par.addParam(RichMesh(p.name, mid, &md, p.label, p.description));
        } else if (p.type == "distance") {
            QJsonObject o = d.toObject();
            double v = o.value("value").toDouble();
            Scalarm absolute = o.value("kind").toString() == "percentage" ? Scalarm(v / 100.0 * diag) : Scalarm(v);
            par.addParam(RichPercentage(p.name, absolute, 0, std::max(diag, absolute), p.label, p.description));
        }
    }
    return par;
}

static QJsonValue valueForPython(const BridgeParam &p, const RichParameterList &par)
{
    if (p.type == "bool") return par.getBool(p.name);
    if (p.type == "int") return par.getInt(p.name);
    if (p.type == "float") return double(par.getFloat(p.name));
    if (p.type == "str") return par.getString(p.name);
    if (p.type == "enum") return par.getEnum(p.name);
    if (p.type == "file_open") return par.getOpenFileName(p.name);
    if (p.type == "file_save") return par.getSaveFileName(p.name);
    if (p.type == "color") {
        QColor c = par.getColor(p.name);
        return QJsonArray{c.red(), c.green(), c.blue(), c.alpha()};
    }
    if (p.type == "mesh") return int(par.getMeshId(p.name));
    if (p.type == "distance") return QJsonObject{{"kind", "absolute"}, {"value", double(par.getAbsPerc(p.name))}};
    return QJsonValue();
}

std::map<std::string, QVariant> MeshlabFiltersBridgePlugin::applyFilter(
    const QAction *a, const RichParameterList &par, MeshDocument &md, unsigned int &postConditionMask,
    vcg::CallBackPos *)
{
    int id = ID(a);
    if (!startError.isEmpty()) throw MLException(startError);
    if (id < 0 || id >= filters.size()) throw MLException("bridge: unknown filter");
    const BridgeFilter &bf = filters[id];
    if (!md.mm()) throw MLException(bf.displayName + ": expected a current mesh, found none");

    QJsonObject params;
    for (const BridgeParam &p : bf.params)
        params.insert(p.name, valueForPython(p, par));
    QByteArray paramsJson = QJsonDocument(params).toJson(QJsonDocument::Compact);

    QString error;
    std::string resultJson;
    {
        GIL gil;
        Ref layers(PyList_New(0));
        for (MeshModel &mm : md.meshIterator()) {
            Ref L(layerToPython(&mm));
            PyList_Append(layers.get(), L.get());
        }
        Ref mod(PyImport_ImportModule(BRIDGE_MODULE));
        Ref out(mod ? PyObject_CallMethod(mod.get(), "apply_from_meshlab", "sOis", qUtf8Printable(bf.name),
                                          layers.get(), int(md.mm()->id()), paramsJson.constData())
                    : nullptr);
        if (!out || !PyDict_Check(out.get()))
            throw MLException(bf.displayName + ": " + QString::fromStdString(fetchPythonError()));
        PyObject *ok = PyDict_GetItemString(out.get(), "ok");
        if (!ok || !PyObject_IsTrue(ok)) {
            PyObject *e = PyDict_GetItemString(out.get(), "error");
            throw MLException(bf.displayName + ": " +
                              (e && PyUnicode_Check(e) ? QString::fromUtf8(PyUnicode_AsUTF8(e)) : QString("failed")));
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
                mm = md.addNewMesh("", label && PyUnicode_Check(label) ? QString::fromUtf8(PyUnicode_AsUTF8(label)) : QString("layer"), false);
                pythonToMeshlab[pid] = int(mm->id());
            } else {
                mm = md.getMesh(unsigned(pid));
            }
            if (!mm) throw MLException(bf.displayName + ": Python wrote to an unknown layer");
            QString err;
            if (!writeBack(L, mm, err)) throw MLException(bf.displayName + ": " + err);
        }
        PyObject *deleted = PyDict_GetItemString(out.get(), "deleted");
        for (Py_ssize_t i = 0; deleted && i < PyList_Size(deleted); ++i)
            md.delMesh(unsigned(PyLong_AsLong(PyList_GetItem(deleted, i))));
        PyObject *cur = PyDict_GetItemString(out.get(), "current");
        if (cur) {
            long c = PyLong_AsLong(cur);
            if (pythonToMeshlab.count(c)) c = pythonToMeshlab[c];
            if (c >= 0 && md.getMesh(unsigned(c)) && md.mm() && long(md.mm()->id()) != c) md.setCurrentMesh(int(c));
        }
        PyObject *res = PyDict_GetItemString(out.get(), "result_json");
        if (res && PyUnicode_Check(res)) resultJson = PyUnicode_AsUTF8(res);
    }
    postConditionMask = postCondition(a);
    std::map<std::string, QVariant> out;
    if (!resultJson.empty()) {
        std::string text = resultJson.size() > 2000 ? resultJson.substr(0, 2000) + "..." : resultJson;
        log("%s: %s", qUtf8Printable(bf.displayName), text.c_str());
        out["result_json"] = QVariant(QString::fromStdString(resultJson));
        // pymeshlab's apply_filter returns the numbers, booleans and 4x4 matrices of the map; hand the
        // result's scalar entries over one by one
        QJsonObject obj = QJsonDocument::fromJson(QByteArray::fromStdString(resultJson)).object();
        for (auto it = obj.begin(); it != obj.end(); ++it) {
            const QJsonValue &v = it.value();
            if (v.isBool()) out[it.key().toStdString()] = QVariant(v.toBool());
            else if (v.isDouble()) out[it.key().toStdString()] = QVariant(v.toDouble());
        }
    }
    return out;
}

MESHLAB_PLUGIN_NAME_EXPORTER(MeshlabFiltersBridgePlugin)
