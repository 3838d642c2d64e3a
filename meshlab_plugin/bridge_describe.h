// Ask the Python registry for its filters (meshlab_filters.meshlab.plugin_bridge.describe_filters_json).
// Include after python_embed.h.
#pragma once

#include "bridge_types.h"
#include "python_embed.h"

#include <QJsonDocument>
#include <cstdio>

namespace mlf {

static const char *BRIDGE_MODULE = "meshlab_filters.meshlab.plugin_bridge";

// The filters, or none with ``error`` set (then every filter call reports it).
inline QVector<BridgeFilter> describeFilters(QString &error)
{
    QVector<BridgeFilter> filters;
    std::string err;
    if (!ensurePython(err)) {
        error = QString::fromStdString(err);
        fprintf(stderr, "meshlab_filters bridge: %s\n", err.c_str());
        return filters;
    }
    QByteArray json;
    {
        GIL gil;
        Ref mod(PyImport_ImportModule(BRIDGE_MODULE));
        Ref res(mod ? PyObject_CallMethod(mod.get(), "describe_filters_json", nullptr) : nullptr);
        if (!res || !PyUnicode_Check(res.get())) {
            error = QString::fromStdString("describe_filters_json failed: " + fetchPythonError());
            fprintf(stderr, "meshlab_filters bridge: %s\n", qUtf8Printable(error));
            return filters;
        }
        json = QByteArray(PyUnicode_AsUTF8(res.get()));
    }
    QJsonDocument doc = QJsonDocument::fromJson(json);
    for (const QJsonValue &fv : doc.object().value("filters").toArray()) {
        QJsonObject f = fv.toObject();
        BridgeFilter bf;
        bf.name = f.value("name").toString();
        bf.displayName = f.value("display_name").toString();
        bf.category = f.value("category").toString();
        bf.description = f.value("description").toString();
        bf.filterClass = f.value("filter_class").toString();
        bf.classBits = f.value("class_bits").toInt();
        bf.variableArity = f.value("arity").toString() == "variable";
        for (const QJsonValue &pv : f.value("params").toArray()) {
            QJsonObject p = pv.toObject();
            BridgeParam bp;
            bp.name = p.value("name").toString();
            bp.type = p.value("type").toString();
            bp.label = p.value("label").toString();
            bp.description = p.value("description").toString();
            bp.defaultValue = p.value("default");
            for (const QJsonValue &c : p.value("choices").toArray())
                bp.choices << c.toString();
            bf.params.push_back(bp);
        }
        filters.push_back(bf);
    }
    return filters;
}

}  // namespace mlf
