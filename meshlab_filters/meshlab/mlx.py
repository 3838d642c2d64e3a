"""MeshLab filter scripts (MLX): read, write, run and record.

An MLX preset is MeshLab's filter-script XML::

    <!DOCTYPE FilterScript>
    <FilterScript>
     <filter name="Remove Duplicate Vertices"/>
     <filter name="Merge Close Vertices">
      <Param type="RichAbsPerc" name="Threshold" value="0.001" min="0" max="1.73"/>
     </filter>
    </FilterScript>

Steps may name MeshLab's built-in filters (by the GUI names MeshLab writes) or
custom filters of this package (by their display names). :func:`run_preset`
runs consecutive built-in steps through pymeshlab's own script machinery
(``load_filter_script`` + ``apply_filter_script``), so each name and parameter
means exactly what it means in MeshLab, and custom steps through the registry.

Relative distances. MeshLab stores a ``RichAbsPerc`` parameter as an absolute
value, which breaks when a preset made on a mesh in metres runs on one in
millimetres. A ``Param`` may carry an extra attribute ``percentage="p"``: the
value is then p % of the bounding-box diagonal of the mesh the step runs on,
recomputed at every run (``value`` holds the absolute distance of the mesh the
preset was saved from, so MeshLab itself, which ignores unknown attributes,
still loads the file).

Security. Files are parsed with :mod:`defusedxml`: entity declarations and
external references are refused.
"""
from __future__ import annotations

import io
import logging
import math
import os
import tempfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from meshlab_filters.io.atomic import atomic_write_text
from meshlab_filters.errors import PresetError

log = logging.getLogger(__name__)

RICH_TYPES = ("RichBool", "RichInt", "RichFloat", "RichString", "RichAbsPerc", "RichDynamicFloat", "RichEnum",
              "RichColor", "RichMatrix44f", "RichMatrix44", "RichPosition", "RichPoint3f", "RichDirection",
              "RichShotf", "RichMesh", "RichOpenFile", "RichSaveFile", "RichFileOpen", "RichFileSave")
#: registry parameter type -> MLX Param type written for it
_MLX_TYPE = {"bool": "RichBool", "int": "RichInt", "float": "RichFloat", "str": "RichString", "enum": "RichEnum",
             "file_open": "RichOpenFile", "file_save": "RichSaveFile", "color": "RichColor", "mesh": "RichMesh",
             "distance": "RichAbsPerc"}
_ACCEPTED = {"bool": {"RichBool"}, "int": {"RichInt"}, "float": {"RichFloat", "RichDynamicFloat"},
             "str": {"RichString"}, "enum": {"RichEnum"}, "file_open": {"RichOpenFile", "RichFileOpen"},
             "file_save": {"RichSaveFile", "RichFileSave"}, "color": {"RichColor"}, "mesh": {"RichMesh"},
             "distance": {"RichAbsPerc"}}


@dataclass
class PresetParam:
    """One ``<Param>``: its attributes in file order (``type``, ``name``, ``value``, ...)."""

    attributes: dict
    line: int | None = None

    @property
    def type(self) -> str:
        return self.attributes.get("type", "")

    @property
    def name(self) -> str:
        return self.attributes.get("name", "")

    @property
    def value(self) -> str | None:
        return self.attributes.get("value")


@dataclass
class PresetStep:
    """One ``<filter name="...">`` with its parameters."""

    name: str
    params: list = field(default_factory=list)
    line: int | None = None

    def param(self, name: str) -> PresetParam | None:
        for p in self.params:
            if p.name == name:
                return p
        return None


@dataclass
class Preset:
    """A parsed MLX filter script."""

    steps: list = field(default_factory=list)
    source: str | None = None

    def __repr__(self) -> str:
        names = ", ".join(s.name for s in self.steps[:4]) + (", ..." if len(self.steps) > 4 else "")
        return f"<Preset {self.source or ''} {len(self.steps)} steps: {names}>"


# ---------------------------------------------------------------------------
# reading
class _Builder:
    """expat target that builds Preset steps and remembers line numbers."""

    def __init__(self, source):
        self.source = source
        self.parser = None
        self.stack = []
        self.steps = []
        self.root_seen = False

    def _line(self):
        return self.parser.parser.CurrentLineNumber if self.parser is not None else None

    def _err(self, msg, line=None):
        return PresetError(f"{self.source}: line {line or self._line()}: {msg}")

    def start(self, tag, attrs):
        depth = len(self.stack)
        line = self._line()
        if depth == 0:
            if tag != "FilterScript":
                raise self._err(f"expected root element <FilterScript>, found <{tag}>")
            self.root_seen = True
        elif depth == 1:
            if tag != "filter":
                raise self._err(f"expected <filter name=\"...\">, found <{tag}>")
            if not attrs.get("name"):
                raise self._err("<filter> without a name attribute")
            self.steps.append(PresetStep(attrs["name"], [], line))
        elif depth == 2:
            if tag != "Param":
                raise self._err(f"expected <Param .../> inside <filter>, found <{tag}>")
            for req in ("type", "name"):
                if req not in attrs:
                    raise self._err(f"<Param> without a {req} attribute in filter '{self.steps[-1].name}'")
            if attrs["type"] not in RICH_TYPES:
                raise self._err(f"parameter '{attrs['name']}' of filter '{self.steps[-1].name}' has unknown type "
                                f"'{attrs['type']}'; expected one of {', '.join(RICH_TYPES)}")
            self.steps[-1].params.append(PresetParam(dict(attrs), line))
        # deeper elements (none in MeshLab's format) are ignored
        self.stack.append(tag)

    def end(self, tag):
        self.stack.pop()

    def data(self, text):
        pass

    def close(self):
        return self.steps


def read_preset(source) -> Preset:
    """Read an MLX file (path, shipped preset name, or XML text) into a :class:`Preset`.

    ``source`` may be a path, the name of a shipped preset (``"cleanup"``), or
    a string starting with ``<`` holding the XML.

    Raises
    ------
    PresetError
        Missing file, malformed or hostile XML, unknown ``Param`` type, or a
        value that does not parse for its type; the message names the file and
        the line.
    """
    import defusedxml.ElementTree as DET
    from defusedxml import DefusedXmlException

    if isinstance(source, Preset):
        return source
    text, name = _preset_text(source)
    builder = _Builder(name)
    parser = DET.DefusedXMLParser(target=builder, forbid_dtd=False, forbid_entities=True, forbid_external=True)
    builder.parser = parser
    try:
        parser.feed(text)
        parser.close()
    except PresetError:
        raise
    except DefusedXmlException as exc:
        raise PresetError(f"{name}: refused hostile XML ({type(exc).__name__}: {exc})") from None
    except Exception as exc:  # expat ParseError and friends
        pos = getattr(exc, "position", None)
        where = f"line {pos[0]}: " if pos else ""
        raise PresetError(f"{name}: {where}malformed XML: {exc}") from None
    if not builder.root_seen:
        raise PresetError(f"{name}: no <FilterScript> element")
    preset = Preset(builder.steps, name)
    for step in preset.steps:
        for p in step.params:
            _check_param_value(p, step, name)
    return preset


def _preset_text(source) -> tuple[str, str]:
    if isinstance(source, str) and source.lstrip().startswith("<"):
        return source, "<string>"
    path = Path(source)
    if not path.exists() and isinstance(source, str) and not os.sep in source and not source.endswith(".mlx"):
        shipped = _presets_root() / f"{source}.mlx"
        if shipped.is_file():
            return shipped.read_text(encoding="utf-8"), f"{source}.mlx (shipped preset)"
        raise PresetError(f"{source}: no such preset file, and no shipped preset of that name "
                          f"(shipped: {', '.join(shipped_presets())})")
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except FileNotFoundError:
        raise PresetError(f"{path}: no such preset file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PresetError(f"{path}: cannot read preset: {exc}") from None


def _presets_root():
    """Where the shipped presets are: the installed ``meshlab_filters.presets``, or ``mlx_presets/`` of a source tree."""
    try:
        return resources.files("meshlab_filters.presets")
    except ModuleNotFoundError:
        tree = Path(__file__).resolve().parents[2] / "mlx_presets"
        if tree.is_dir():
            return tree
        raise PresetError("the shipped presets are missing: reinstall meshlab_filters") from None


def shipped_presets() -> list[str]:
    """Names of the presets shipped in ``mlx_presets/``."""
    return sorted(p.name[:-4] for p in _presets_root().iterdir() if p.name.endswith(".mlx"))


def shipped_preset_path(name: str) -> Path:
    """Path of a shipped preset file."""
    p = _presets_root() / f"{name}.mlx"
    if not p.is_file():
        raise PresetError(f"no shipped preset {name!r}; shipped: {', '.join(shipped_presets())}")
    return Path(str(p))


_BOOL = {"true": True, "false": False, "1": True, "0": False}


def _float(text, p, step, src):
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise PresetError(f"{src}: line {p.line}: parameter '{p.name}' of filter '{step.name}' ({p.type}): "
                          f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise PresetError(f"{src}: line {p.line}: parameter '{p.name}' of filter '{step.name}': expected a finite number, got {text!r}")
    return v


def _check_param_value(p: PresetParam, step: PresetStep, src: str) -> None:
    t, a = p.type, p.attributes
    where = f"{src}: line {p.line}: parameter '{p.name}' of filter '{step.name}' ({t})"
    if t in ("RichBool",):
        if str(a.get("value", "")).lower() not in _BOOL:
            raise PresetError(f"{where}: expected true or false, got {a.get('value')!r}")
    elif t in ("RichInt", "RichEnum", "RichMesh"):
        try:
            int(a.get("value", ""))
        except ValueError:
            raise PresetError(f"{where}: expected an integer, got {a.get('value')!r}") from None
    elif t in ("RichFloat", "RichAbsPerc", "RichDynamicFloat"):
        _float(a.get("value"), p, step, src)
        if "percentage" in a:
            v = _float(a["percentage"], p, step, src)
            if v < 0:
                raise PresetError(f"{where}: expected percentage ≥ 0, got {v}")
    elif t == "RichColor":
        for c in "RGBA":
            if c in a:
                try:
                    int(a[c])
                except ValueError:
                    raise PresetError(f"{where}: expected integer colour component {c}, got {a[c]!r}") from None
    elif t in ("RichPosition", "RichPoint3f", "RichDirection"):
        for c in "xyz":
            _float(a.get(c), p, step, src)
    elif t in ("RichMatrix44f", "RichMatrix44"):
        for i in range(16):
            _float(a.get(f"val{i}"), p, step, src)


# ---------------------------------------------------------------------------
# writing
def _quote(value: str) -> str:
    return '"' + str(value).replace("&", "&amp;").replace("<", "&lt;").replace('"', "&quot;").replace("\n", "&#10;").replace("\t", "&#9;").replace("\r", "&#13;") + '"'


def preset_to_text(preset: Preset) -> str:
    """Serialise a :class:`Preset` as MeshLab writes filter scripts."""
    out = io.StringIO()
    out.write("<!DOCTYPE FilterScript>\n<FilterScript>\n")
    for step in preset.steps:
        if not step.params:
            out.write(f" <filter name={_quote(step.name)}/>\n")
            continue
        out.write(f" <filter name={_quote(step.name)}>\n")
        for p in step.params:
            attrs = " ".join(f"{k}={_quote(v)}" for k, v in p.attributes.items())
            out.write(f"  <Param {attrs}/>\n")
        out.write(" </filter>\n")
    out.write("</FilterScript>\n")
    return out.getvalue()


def write_preset(path, preset: Preset) -> None:
    """Write a :class:`Preset` to ``path`` atomically."""
    atomic_write_text(path, preset_to_text(preset))


# ---------------------------------------------------------------------------
# built-in filter names and parameters known to this pymeshlab
_builtin_names_cache: dict = {}


def _plugin_blobs():
    if "blobs" not in _builtin_names_cache:
        import pymeshlab

        plugdir = Path(pymeshlab.__file__).parent / "lib" / "plugins"
        _builtin_names_cache["blobs"] = [p.read_bytes() for p in sorted(plugdir.glob("*filter*"))]
    return _builtin_names_cache["blobs"]


def is_builtin_filter_name(name: str) -> bool:
    """Whether pymeshlab's plugins define a filter with this GUI name.

    pymeshlab offers no table of MeshLab GUI names, so the names are looked up
    in the strings of its filter plugins (a name found nowhere is surely
    unknown).
    """
    cache = _builtin_names_cache.setdefault("names", {})
    if name not in cache:
        needles = (name.encode("utf-8"), name.encode("utf-16-le"))
        cache[name] = any(n in b for b in _plugin_blobs() for n in needles)
    return cache[name]


def _builtin_param_names() -> set[str]:
    """Lower-cased names of every parameter of every pymeshlab filter."""
    if "params" not in _builtin_names_cache:
        import pymeshlab

        from meshlab_filters.meshlab.adapter import quiet_stdout

        ms = pymeshlab.MeshSet()
        ms.create_cube()
        names = set()
        with quiet_stdout():
            for f in pymeshlab.filter_list():
                try:
                    names |= {k.lower() for k in ms.filter_parameter_values(f)}
                except Exception:
                    pass
        _builtin_names_cache["params"] = names
    return _builtin_names_cache["params"]


def check_preset(preset: Preset) -> None:
    """Check every step's filter and parameter names before anything runs.

    Custom steps are checked exactly against their declaration; built-in
    steps by name against pymeshlab's plugins, and each parameter name against
    the parameters of all pymeshlab filters (MLX names are pymeshlab's in
    lower case).

    Raises
    ------
    PresetError
        Naming the file, the line and the problem.
    """
    from meshlab_filters.meshlab.registry import find_by_display_name

    src = preset.source or "<preset>"
    for step in preset.steps:
        spec = find_by_display_name(step.name)
        if spec is not None:
            known = {p.name: p for p in spec.params}
            for p in step.params:
                if p.name not in known:
                    raise PresetError(f"{src}: line {p.line}: unknown parameter '{p.name}' for filter '{step.name}'; "
                                      f"expected one of {', '.join(known)}")
                want = _ACCEPTED[known[p.name].type]
                if p.type not in want:
                    raise PresetError(f"{src}: line {p.line}: parameter '{p.name}' of filter '{step.name}': "
                                      f"expected type {'/'.join(sorted(want))}, got {p.type}")
            continue
        if not is_builtin_filter_name(step.name):
            raise PresetError(f"{src}: line {step.line}: unknown filter '{step.name}': neither a MeshLab filter known "
                              "to pymeshlab nor a custom filter of meshlab_filters (see meshlab_filters.filter_list())")
        allp = _builtin_param_names()
        for p in step.params:
            if p.name.lower() not in allp:
                raise PresetError(f"{src}: line {p.line}: unknown parameter '{p.name}' for MeshLab filter '{step.name}'")


# ---------------------------------------------------------------------------
# running
def _custom_kwargs(step: PresetStep, spec, src: str) -> dict:
    kw = {}
    for p in step.params:
        par = spec.param(p.name)
        a = p.attributes
        t = par.type
        if t == "bool":
            kw[p.name] = _BOOL[a["value"].lower()]
        elif t == "int":
            kw[p.name] = int(a["value"])
        elif t == "float":
            kw[p.name] = float(a["value"])
        elif t == "str" or t in ("file_open", "file_save"):
            kw[p.name] = a.get("value", "")
        elif t == "enum":
            idx = int(a["value"])
            if not 0 <= idx < len(par.choices):
                raise PresetError(f"{src}: line {p.line}: parameter '{p.name}' of filter '{step.name}': enum index {idx} "
                                  f"out of range 0..{len(par.choices) - 1}")
            kw[p.name] = idx
        elif t == "color":
            kw[p.name] = tuple(int(a.get(c, 255)) for c in "RGBA")
        elif t == "mesh":
            kw[p.name] = None if int(a["value"]) < 0 else int(a["value"])
        elif t == "distance":
            if "percentage" in a:
                kw[p.name] = ("percentage", float(a["percentage"]))
            else:
                kw[p.name] = ("absolute", float(a["value"]))
    return kw


def _builtin_run_text(steps, ms) -> str:
    """MLX text of built-in steps, with relative distances made absolute for ``ms``."""
    diag = float(ms.current_mesh().bounding_box().diagonal()) if ms.mesh_number() else 0.0
    out = []
    for s in steps:
        params = []
        for p in s.params:
            a = dict(p.attributes)
            if "percentage" in a:
                a["value"] = repr(float(a["percentage"]) / 100.0 * diag)
                del a["percentage"]
            params.append(PresetParam(a, p.line))
        out.append(PresetStep(s.name, params, s.line))
    return preset_to_text(Preset(out))


def _pymeshlab_script_steps(ms) -> list[PresetStep]:
    from meshlab_filters.meshlab.adapter import kept_working_directory

    fd, path = tempfile.mkstemp(suffix=".mlx")
    os.close(fd)
    try:
        with kept_working_directory():
            ms.save_filter_script(path)
        return read_preset(path).steps
    finally:
        os.unlink(path)


def _load_script_steps(ms, steps) -> None:
    from meshlab_filters.meshlab.adapter import kept_working_directory, quiet_stdout

    fd, path = tempfile.mkstemp(suffix=".mlx")
    os.close(fd)
    try:
        Path(path).write_text(preset_to_text(Preset(steps)), encoding="utf-8")
        ms.clear_filter_script()
        with quiet_stdout(), kept_working_directory():
            ms.load_filter_script(path)
    finally:
        os.unlink(path)


def run_preset(ms, preset) -> list:
    """Run an MLX preset on ``ms``; built-in and custom steps mixed.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
    preset : str, path or Preset
        A file, the name of a shipped preset (``"cleanup"``) or a parsed preset.

    Returns
    -------
    list
        The result of each custom step (dict or None), in order.

    Raises
    ------
    PresetError
        Bad preset (checked before any step runs), or a step that fails (the
        message names the step's line).
    """
    import pymeshlab

    from meshlab_filters.meshlab.adapter import kept_working_directory, quiet_stdout
    from meshlab_filters.meshlab.registry import apply_custom_filter, find_by_display_name

    preset = read_preset(preset)
    check_preset(preset)
    src = preset.source or "<preset>"
    results = []
    i = 0
    steps = preset.steps
    while i < len(steps):
        spec = find_by_display_name(steps[i].name)
        if spec is not None:
            step = steps[i]
            try:
                results.append(apply_custom_filter(ms, spec.name, **_custom_kwargs(step, spec, src)))
            except PresetError:
                raise
            except Exception as exc:
                raise PresetError(f"{src}: line {step.line}: filter '{step.name}' failed: {exc}") from exc
            i += 1
            continue
        j = i
        while j < len(steps) and find_by_display_name(steps[j].name) is None:
            j += 1
        run = steps[i:j]
        history = _pymeshlab_script_steps(ms)
        fd, path = tempfile.mkstemp(suffix=".mlx")
        os.close(fd)
        try:
            Path(path).write_text(_builtin_run_text(run, ms), encoding="utf-8")
            with quiet_stdout(), kept_working_directory():
                ms.load_filter_script(path)
                try:
                    ms.apply_filter_script()
                except pymeshlab.PyMeshLabException as exc:
                    raise PresetError(f"{src}: lines {run[0].line}-{run[-1].line}: MeshLab filters "
                                      f"({', '.join(s.name for s in run)}) failed: {str(exc).strip()}") from None
        finally:
            os.unlink(path)
            applied = _pymeshlab_script_steps(ms)
            _load_script_steps(ms, history + applied)
        notes = builtin_annotations(ms)
        for k, step in enumerate(run):
            rel = {p.name: p.attributes["percentage"] for p in step.params if "percentage" in p.attributes}
            if rel:
                notes[len(history) + k] = rel
        i = j
    return results


def builtin_annotations(ms) -> dict:
    """Relative distances of built-in steps run from presets: ``{step index: {param: percentage}}``.

    pymeshlab's own record keeps only absolute values, so the percentage a
    preset gave is remembered in the MeshSet's record
    (:class:`~meshlab_filters.meshlab.registry.MeshSetRecord`, beside the
    custom steps) and written back by :func:`save_filter_script`.
    """
    from meshlab_filters.meshlab.registry import meshset_record

    return meshset_record(ms).annotations


_ATTR_ORDER = ("type", "name", "value", "min", "max", "percentage", "enum_cardinality")


def _canonical(step: PresetStep, rel: dict | None = None) -> PresetStep:
    """Attributes in a fixed order (pymeshlab's order varies from run to run)."""
    params = []
    for p in step.params:
        a = dict(p.attributes)
        if rel and p.name in rel:
            a["percentage"] = rel[p.name]
        keys = [k for k in _ATTR_ORDER if k in a]
        keys += sorted((k for k in a if k.startswith("enum_val")), key=lambda k: int(k[8:]) if k[8:].isdigit() else 0)
        keys += [k for k in ("description", "tooltip") if k in a]
        keys += sorted(k for k in a if k not in keys)
        params.append(PresetParam({k: a[k] for k in keys}, p.line))
    return PresetStep(step.name, params, step.line)


def recorded_preset(ms) -> Preset:
    """The chain applied to ``ms`` so far (built-ins and custom filters) as a :class:`Preset`."""
    from meshlab_filters.meshlab.registry import get_filter, recorded_steps

    notes = builtin_annotations(ms)
    builtin = [_canonical(s, notes.get(i)) for i, s in enumerate(_pymeshlab_script_steps(ms))]
    custom = list(recorded_steps(ms))
    out = []
    k = 0
    for idx, b in enumerate(builtin + [None]):
        while k < len(custom) and custom[k].builtin_index <= idx:
            out.append(_custom_step(get_filter(custom[k].name), custom[k].params))
            k += 1
        if b is not None:
            out.append(b)
    while k < len(custom):
        out.append(_custom_step(get_filter(custom[k].name), custom[k].params))
        k += 1
    return Preset(out, None)


def _fmt_float(v: float) -> str:
    return repr(float(v))


def _custom_step(spec, params: dict) -> PresetStep:
    out = []
    for p in spec.params:
        v = params[p.name]
        a = {"type": _MLX_TYPE[p.type], "name": p.name}
        if p.type == "bool":
            a["value"] = "true" if v else "false"
        elif p.type in ("int",):
            a["value"] = str(int(v))
        elif p.type == "float":
            a["value"] = _fmt_float(v)
        elif p.type == "enum":
            a["value"] = str(p.choices.index(v))
            a["enum_cardinality"] = str(len(p.choices))
            for i, c in enumerate(p.choices):
                a[f"enum_val{i}"] = c
        elif p.type == "color":
            a.update({"value": "", **{c: str(x) for c, x in zip("RGBA", v)}})
        elif p.type == "mesh":
            a["value"] = "-1" if v is None else str(int(v))
        elif p.type == "distance":
            kind, given, absolute = v
            a["value"] = _fmt_float(absolute)
            a["min"] = "0"
            if kind == "percentage":
                a["percentage"] = _fmt_float(given)
        else:
            a["value"] = str(v)
        a["description"] = p.label
        a["tooltip"] = p.description
        out.append(PresetParam(a))
    return PresetStep(spec.display_name, out)


def save_filter_script(ms, path) -> None:
    """Write the whole chain applied to ``ms`` (built-in and custom filters, in order) as MLX.

    Reading the file back with :func:`read_preset` and writing it again gives
    the same text; :func:`run_preset` replays it.
    """
    write_preset(path, recorded_preset(ms))
