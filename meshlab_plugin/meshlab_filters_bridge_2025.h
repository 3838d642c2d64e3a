// The bridge plugin for MeshLab 2025.07 (FilterPlugin interface), as bundled in
// pymeshlab 2025.7.post1 (version string "2025.07d": double precision). Loaded
// with pymeshlab.load_plugin(); pymeshlab then runs our filters by their
// pymeshlab names (apply_filter) and MLX display names (load/apply_filter_script).
#pragma once

#include <common/plugins/interfaces/filter_plugin.h>

#include "bridge_types.h"

class MeshlabFiltersBridgePlugin : public QObject, public FilterPlugin
{
    Q_OBJECT
    MESHLAB_PLUGIN_IID_EXPORTER(FILTER_PLUGIN_IID)
    Q_INTERFACES(FilterPlugin)

public:
    MeshlabFiltersBridgePlugin();

    QString pluginName() const override;
    QString filterName(ActionIDType filter) const override;
    QString pythonFilterName(ActionIDType filter) const override;
    QString filterInfo(ActionIDType filter) const override;
    FilterClass getClass(const QAction *a) const override;
    FilterArity filterArity(const QAction *a) const override;
    int getPreConditions(const QAction *a) const override;
    int postCondition(const QAction *a) const override;
    RichParameterList initParameterList(const QAction *a, const MeshDocument &md) override;
    std::map<std::string, QVariant> applyFilter(const QAction *a, const RichParameterList &par, MeshDocument &md,
                                                unsigned int &postConditionMask, vcg::CallBackPos *cb) override;

private:
    QVector<BridgeFilter> filters;
    QString startError;
};
