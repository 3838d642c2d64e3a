// MeshLab layer <-> Python dict of little-endian buffers, shared by the
// MeshLab 2020.09 and 2025.07 builds of the bridge plugin (both keep vcg's
// CMeshO inside MeshModel). Include after Python.h and MeshLab's headers.
#pragma once

#include <vcg/complex/algorithms/update/bounding.h>
#include <vcg/complex/algorithms/update/normal.h>
#include <vcg/complex/algorithms/update/selection.h>
#include <vcg/complex/algorithms/update/topology.h>

#include <cstdio>
#include <cstdlib>
#include <vector>

namespace mlf {

// ---------------------------------------------------------------------------
// MeshLab layer <-> Python dict of little-endian buffers
template <class T>
inline PyObject *bytesOf(const std::vector<T> &v)
{
    return PyBytes_FromStringAndSize(reinterpret_cast<const char *>(v.data()), Py_ssize_t(v.size() * sizeof(T)));
}

inline void setItem(PyObject *dict, const char *key, PyObject *value)
{
    PyDict_SetItemString(dict, key, value);
    Py_DECREF(value);
}

inline PyObject *layerToPython(MeshModel *mm)
{
    CMeshO &m = mm->cm;
    vcg::tri::Allocator<CMeshO>::CompactEveryVector(m);
    const size_t n = m.vert.size(), nf = m.face.size(), ne = m.edge.size();
    std::vector<double> v(3 * n), nor(3 * n), q, col;
    std::vector<unsigned char> sel(n);
    std::vector<int> f(3 * nf), e(2 * ne);
    const bool hasColor = mm->hasDataMask(MeshModel::MM_VERTCOLOR);
    const bool hasQuality = mm->hasDataMask(MeshModel::MM_VERTQUALITY);
    if (hasColor) col.resize(4 * n);
    if (hasQuality) q.resize(n);
    for (size_t i = 0; i < n; ++i) {
        const CVertexO &vi = m.vert[i];
        for (int k = 0; k < 3; ++k) {
            v[3 * i + k] = double(vi.cP()[k]);
            nor[3 * i + k] = double(vi.cN()[k]);
        }
        sel[i] = vi.IsS() ? 1 : 0;
        if (hasColor)
            for (int k = 0; k < 4; ++k) col[4 * i + k] = vi.cC()[k] / 255.0;
        if (hasQuality) q[i] = double(vi.cQ());
    }
    for (size_t i = 0; i < nf; ++i)
        for (int k = 0; k < 3; ++k) f[3 * i + k] = int(vcg::tri::Index(m, m.face[i].cV(k)));
    for (size_t i = 0; i < ne; ++i)
        for (int k = 0; k < 2; ++k) e[2 * i + k] = int(vcg::tri::Index(m, m.edge[i].cV(k)));
    std::vector<double> T(16);
    for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) T[4 * r + c] = double(m.Tr.ElementAt(r, c));

    PyObject *d = PyDict_New();
    setItem(d, "id", PyLong_FromLong(mm->id()));
    setItem(d, "label", PyUnicode_FromString(qUtf8Printable(mm->label())));
    setItem(d, "n_vertices", PyLong_FromSize_t(n));
    setItem(d, "n_faces", PyLong_FromSize_t(nf));
    setItem(d, "vertices", bytesOf(v));
    setItem(d, "faces", bytesOf(f));
    setItem(d, "edges", bytesOf(e));
    if (mm->hasDataMask(MeshModel::MM_VERTNORMAL) && nf > 0)
        setItem(d, "normals", bytesOf(nor));
    if (hasColor) setItem(d, "colors", bytesOf(col));
    if (hasQuality) setItem(d, "quality", bytesOf(q));
    bool anySelected = false;
    for (unsigned char s : sel) anySelected |= (s != 0);
    if (anySelected) setItem(d, "selection", bytesOf(sel));
    setItem(d, "transform", bytesOf(T));

    std::vector<std::string> names;
    vcg::tri::Allocator<CMeshO>::GetAllPerVertexAttribute<Scalarm>(m, names);
    PyObject *attrs = PyDict_New();
    for (const std::string &name : names) {
        if (name.empty()) continue;
        auto h = vcg::tri::Allocator<CMeshO>::FindPerVertexAttribute<Scalarm>(m, name);
        if (!vcg::tri::Allocator<CMeshO>::IsValidHandle(m, h)) continue;
        std::vector<double> a(n);
        for (size_t i = 0; i < n; ++i) a[i] = double(h[i]);
        setItem(attrs, name.c_str(), bytesOf(a));
    }
    setItem(d, "attributes", attrs);
    return d;
}

// Borrowed bytes of dict[key] (nullptr when absent or not bytes).
inline const char *bufferOf(PyObject *dict, const char *key, Py_ssize_t &size)
{
    PyObject *o = PyDict_GetItemString(dict, key);
    if (!o || !PyBytes_Check(o)) { size = 0; return nullptr; }
    size = PyBytes_Size(o);
    return PyBytes_AsString(o);
}

inline bool writeBack(PyObject *L, MeshModel *mm, QString &error)
{
    CMeshO &m = mm->cm;
    const long n = PyLong_AsLong(PyDict_GetItemString(L, "n_vertices"));
    const long nf = PyLong_AsLong(PyDict_GetItemString(L, "n_faces"));
    Py_ssize_t sz;
    if (const char *b = bufferOf(L, "vertices", sz)) {  // new geometry
        const double *v = reinterpret_cast<const double *>(b);
        Py_ssize_t fsz, esz;
        const int *f = reinterpret_cast<const int *>(bufferOf(L, "faces", fsz));
        const int *e = reinterpret_cast<const int *>(bufferOf(L, "edges", esz));
        if (sz != Py_ssize_t(n * 3 * sizeof(double)) || fsz != Py_ssize_t(nf * 3 * sizeof(int))) {
            error = "bridge: inconsistent geometry buffers from Python";
            return false;
        }
        const long ne = e ? long(esz / (2 * sizeof(int))) : 0;
        m.Clear();
        vcg::tri::Allocator<CMeshO>::AddVertices(m, n);
        for (long i = 0; i < n; ++i) m.vert[i].P() = Point3m(Scalarm(v[3 * i]), Scalarm(v[3 * i + 1]), Scalarm(v[3 * i + 2]));
        if (nf) {
            vcg::tri::Allocator<CMeshO>::AddFaces(m, nf);
            for (long i = 0; i < nf; ++i)
                for (int k = 0; k < 3; ++k) m.face[i].V(k) = &m.vert[f[3 * i + k]];
        }
        if (ne) {
            vcg::tri::Allocator<CMeshO>::AddEdges(m, ne);
            for (long i = 0; i < ne; ++i)
                for (int k = 0; k < 2; ++k) m.edge[i].V(k) = &m.vert[e[2 * i + k]];
        }
        if (mm->hasDataMask(MeshModel::MM_FACEFACETOPO)) vcg::tri::UpdateTopology<CMeshO>::FaceFace(m);
        if (mm->hasDataMask(MeshModel::MM_VERTFACETOPO)) vcg::tri::UpdateTopology<CMeshO>::VertexFace(m);
        vcg::tri::UpdateBounding<CMeshO>::Box(m);
        if (nf) vcg::tri::UpdateNormal<CMeshO>::PerVertexNormalizedPerFaceNormalized(m);
    } else if (long(m.vert.size()) != n) {
        error = "bridge: Python returned per-vertex data for a different vertex count";
        return false;
    }
    if (const char *b = bufferOf(L, "normals", sz)) {
        const double *a = reinterpret_cast<const double *>(b);
        if (sz == Py_ssize_t(n * 3 * sizeof(double)))
            for (long i = 0; i < n; ++i) m.vert[i].N() = Point3m(Scalarm(a[3 * i]), Scalarm(a[3 * i + 1]), Scalarm(a[3 * i + 2]));
        mm->updateDataMask(MeshModel::MM_VERTNORMAL);
    }
    if (const char *b = bufferOf(L, "colors", sz)) {
        const double *a = reinterpret_cast<const double *>(b);
        mm->updateDataMask(MeshModel::MM_VERTCOLOR);
        if (sz == Py_ssize_t(n * 4 * sizeof(double)))
            for (long i = 0; i < n; ++i)
                for (int k = 0; k < 4; ++k) {
                    double c = a[4 * i + k] * 255.0 + 0.5;
                    m.vert[i].C()[k] = (unsigned char)(c < 0 ? 0 : (c > 255 ? 255 : c));
                }
    }
    if (getenv("MESHLAB_FILTERS_BRIDGE_DEBUG"))
        fprintf(stderr, "meshlab_filters bridge: layer %d <- n=%ld geometry=%d colors=%d quality=%d attributes=%d\n", mm->id(), n,
                PyDict_GetItemString(L, "vertices") != nullptr, PyDict_GetItemString(L, "colors") != nullptr,
                PyDict_GetItemString(L, "quality") != nullptr, PyDict_GetItemString(L, "attributes") != nullptr);
    if (getenv("MESHLAB_FILTERS_BRIDGE_DEBUG") && n > 0)
        fprintf(stderr, "meshlab_filters bridge: layer %d vertex 0 colour %d %d %d %d, colour buffer %zd bytes\n", mm->id(),
                m.vert[0].C()[0], m.vert[0].C()[1], m.vert[0].C()[2], m.vert[0].C()[3], sz);
    if (const char *b = bufferOf(L, "quality", sz)) {
        const double *a = reinterpret_cast<const double *>(b);
        mm->updateDataMask(MeshModel::MM_VERTQUALITY);
        if (sz == Py_ssize_t(n * sizeof(double)))
            for (long i = 0; i < n; ++i) m.vert[i].Q() = a[i];
    }
    if (const char *b = bufferOf(L, "selection", sz)) {
        if (sz == Py_ssize_t(n))
            for (long i = 0; i < n; ++i) { if (b[i]) m.vert[i].SetS(); else m.vert[i].ClearS(); }
        m.svn = int(vcg::tri::UpdateSelection<CMeshO>::VertexCount(m));
    }
    PyObject *attrs = PyDict_GetItemString(L, "attributes");
    if (attrs && PyDict_Check(attrs)) {
        PyObject *key, *value;
        Py_ssize_t pos = 0;
        while (PyDict_Next(attrs, &pos, &key, &value)) {
            if (!PyUnicode_Check(key) || !PyBytes_Check(value) || PyBytes_Size(value) != Py_ssize_t(n * sizeof(double)))
                continue;
            const double *a = reinterpret_cast<const double *>(PyBytes_AsString(value));
            auto h = vcg::tri::Allocator<CMeshO>::GetPerVertexAttribute<Scalarm>(m, PyUnicode_AsUTF8(key));
            for (long i = 0; i < n; ++i) h[i] = Scalarm(a[i]);
        }
    }
    if (const char *b = bufferOf(L, "transform", sz)) {
        if (sz == Py_ssize_t(16 * sizeof(double))) {
            const double *a = reinterpret_cast<const double *>(b);
            for (int r = 0; r < 4; ++r)
                for (int c = 0; c < 4; ++c) m.Tr.ElementAt(r, c) = Scalarm(a[4 * r + c]);
        }
    }
    return true;
}

}  // namespace mlf
