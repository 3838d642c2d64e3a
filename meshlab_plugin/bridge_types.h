// The filter descriptions the Python registry gives the bridge plugin.
#pragma once

#include <QJsonArray>
#include <QJsonObject>
#include <QString>
#include <QStringList>
#include <QVector>

struct BridgeParam {
    QString name, type, label, description;
    QJsonValue defaultValue;
    QStringList choices;
};

struct BridgeFilter {
    QString name, displayName, category, description, filterClass;
    int classBits = 0;
    bool variableArity = false;
    QVector<BridgeParam> params;
};
