// One generic MeshLab filter plugin exposing every filter of the Python
// registry of meshlab_filters (issue 9). Built against MeshLab 2020.09
// (MeshFilterInterface, single precision: Debian 12's meshlab package).
#pragma once

#include <common/interfaces.h>

#include "bridge_types.h"

class MeshlabFiltersBridgePlugin : public QObject, public MeshFilterInterface
{
    Q_OBJECT
    MESHLAB_PLUGIN_IID_EXPORTER(MESH_FILTER_INTERFACE_IID)
    Q_INTERFACES(MeshFilterInterface)

public:
    MeshlabFiltersBridgePlugin();

    QString pluginName() const override;
    QString filterName(FilterIDType filter) const override;
    QString filterInfo(FilterIDType filter) const override;
    FilterClass getClass(QAction *a) override;
    FILTER_ARITY filterArity(QAction *a) const override;
    int getPreConditions(QAction *a) const override;
    int getRequirements(QAction *a) override;
    int postCondition(QAction *a) const override;
    void initParameterSet(QAction *a, MeshDocument &md, RichParameterList &par) override;
    bool applyFilter(QAction *a, MeshDocument &md, const RichParameterList &par, vcg::CallBackPos *cb) override;

private:
    QVector<BridgeFilter> filters;
    QString startError;
};
