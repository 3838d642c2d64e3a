"""What the options dataclasses of the algorithms share: keyword overrides, a short repr, the record.

Each algorithm keeps its knobs in one frozen dataclass, next to its code and in
the style of :class:`~meshlab_filters.registration.icp.ICPCriteria` (checked in
``__post_init__``): :class:`~meshlab_filters.segmentation.segment_by_skeleton.SegmentationOptions`
(thesis 4.2), :class:`~meshlab_filters.skeleton.realign_to_segmentation.RealignmentOptions`
(4.3), :class:`~meshlab_filters.tracking.track_frame.TrackingOptions` (Fig. 4.9;
it holds the two others) and
:class:`~meshlab_filters.registration.register_parts_over_time.TemporalRegistrationOptions`
(6.3; it holds an ``ICPCriteria``). The field defaults are the only home of the
defaults: the core functions, the folder pipelines, the command line and the
MeshLab filters read them from there.

:class:`Options`, their base, gives

- :meth:`Options.from_keywords`, the one implementation of the keyword overrides
  of the core functions (``segment_by_skeleton(V, F, skel, inward_rays=False)``
  is ``options=SegmentationOptions(inward_rays=False)``); a keyword naming a
  field of a nested options object (``track_frame(..., inward_cosine=0.5)``) goes
  to it; an unknown keyword is a :class:`TypeError`, as for any function;
- a repr that lists only the fields that differ from the defaults
  (``TrackingOptions(max_iterations=4)``), which ``eval`` reads back;
- :meth:`Options.record`, ``dataclasses.asdict`` as plain JSON values: the
  parameters a folder run records in ``report.json`` and compares on resume, and
  :meth:`Options.from_record` to read them back.

Arrays only: this module never imports pymeshlab.
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from meshlab_filters.errors import InvalidParameterError

__all__ = ["Options", "check_bool", "check_int", "check_number", "check_choice", "check_names"]


class Options:
    """Base of the frozen options dataclasses (see the module docstring).

    A subclass is declared ``@dataclass(frozen=True, repr=False)`` and checks
    its fields in ``__post_init__`` with :func:`check_bool`, :func:`check_int`,
    :func:`check_number`, ... (which also normalise the value: ``20`` becomes
    ``20.0`` for a float field, ``np.float64`` a ``float``).
    """

    __slots__ = ()

    @classmethod
    def from_keywords(cls, options=None, /, **overrides):
        """``options`` (default: the defaults) with the keyword ``overrides`` applied.

        Parameters
        ----------
        options : instance of this class, optional
        **overrides
            Field values; a name that is not a field of this class but of
            exactly one nested options object (a field whose value is a
            dataclass) replaces that field of it.

        Returns
        -------
        instance of this class

        Raises
        ------
        TypeError
            ``options`` of another type, or a keyword that names no option.
        InvalidParameterError
            A value out of its range (from ``__post_init__``).
        """
        if options is None:
            options = cls()
        elif not isinstance(options, cls):
            raise TypeError(f"options: expected a {cls.__name__} or None, got {type(options).__name__}")
        return options.replace(**overrides) if overrides else options

    def replace(self, **changes):
        """A copy with ``changes`` (fields of this class or, by name, of its nested options)."""
        own = {f.name for f in dataclasses.fields(self)}
        top = {k: v for k, v in changes.items() if k in own}
        nested: dict = {}
        for key, value in changes.items():
            if key in own:
                continue
            holders = [h for h, names in self._nested_names().items() if key in names]
            if len(holders) != 1:
                known = ", ".join(sorted(self.option_names()))
                why = (f"it is a field of {' and '.join(holders)}; give it inside one of them" if holders else
                       f"expected one of {known}")
                raise TypeError(f"unexpected keyword argument {key!r} for {type(self).__name__}: {why}")
            nested.setdefault(holders[0], {})[key] = value
        for holder, kw in nested.items():
            sub = top.get(holder, getattr(self, holder))
            top[holder] = sub.replace(**kw) if isinstance(sub, Options) else dataclasses.replace(sub, **kw)
        return dataclasses.replace(self, **top)

    def _nested_names(self) -> dict:
        """``field -> option names`` of the fields that hold options (dataclass) objects."""
        out = {}
        for f in dataclasses.fields(self):
            sub = getattr(self, f.name)
            if dataclasses.is_dataclass(sub) and not isinstance(sub, type):
                out[f.name] = tuple(sub.option_names()) if isinstance(sub, Options) else \
                    tuple(g.name for g in dataclasses.fields(sub))
        return out

    @classmethod
    def option_names(cls) -> tuple:
        """Every name :meth:`from_keywords` accepts: the fields, then those of the nested options."""
        default = cls()
        names = [f.name for f in dataclasses.fields(cls)]
        for sub in default._nested_names().values():
            names.extend(n for n in sub if n not in names)
        return tuple(names)

    def record(self) -> dict:
        """``dataclasses.asdict(self)`` as JSON values (tuples as lists): the resume record of a folder run."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_record(cls, record: dict):
        """Rebuild the options from :meth:`record` (nested options included); unknown keys are a TypeError."""
        defaults = cls()
        kw = {}
        for key, value in dict(record).items():
            default = getattr(defaults, key, None)
            if isinstance(value, dict) and dataclasses.is_dataclass(default):
                sub = type(default)
                value = sub.from_record(value) if issubclass(sub, Options) else sub(**value)
            elif isinstance(value, list):
                value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
            kw[key] = value
        return cls(**kw)

    def __repr__(self) -> str:
        default = type(self)()
        changed = [f"{f.name}={getattr(self, f.name)!r}" for f in dataclasses.fields(self)
                   if f.repr and not _same(getattr(self, f.name), getattr(default, f.name))]
        return f"{type(self).__name__}({', '.join(changed)})"


def _same(a, b) -> bool:
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001 - arrays and the like: compare their repr
        return repr(a) == repr(b)


# ---------------------------------------------------------------------------
# checks for __post_init__: each raises InvalidParameterError("Owner.field: expected ..., got ...") and
# returns the normalised value (set it with object.__setattr__ in a frozen dataclass)
def _where(owner, name: str) -> str:
    return f"{owner if isinstance(owner, str) else type(owner).__name__}.{name}"


def check_bool(owner, name: str, value) -> bool:
    """``value`` as a bool; anything but ``True``/``False`` (or numpy's) is refused."""
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidParameterError(f"{_where(owner, name)}: expected True or False, got {value!r}")
    return bool(value)


def check_int(owner, name: str, value, low: int = 0) -> int:
    """``value`` as an int ``>= low`` (a bool is refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < low:
        raise InvalidParameterError(f"{_where(owner, name)}: expected an integer >= {low}, got {value!r}")
    return int(value)


def check_number(owner, name: str, value, low: float = -math.inf, high: float = math.inf, *,
                 include_low: bool = True, include_high: bool = True, allow_none: bool = False,
                 allow_inf: bool = False) -> float | None:
    """``value`` as a float in the interval from ``low`` to ``high`` (ends as given); NaN is refused.

    ``allow_inf`` accepts ``+inf`` as the upper end (e.g. "no limit"); ``allow_none`` accepts None.
    """
    if value is None and allow_none:
        return None
    span = f"{'[' if include_low else '('}{low:g}, {high:g}{']' if include_high else ')'}"
    what = f"a number in {span}" + (" or None" if allow_none else "") + (" (inf allowed)" if allow_inf else "")
    ok = not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))
    if ok:
        v = float(value)
        ok = not math.isnan(v) and (math.isfinite(v) or (allow_inf and v == math.inf))
        ok = ok and (v >= low if include_low else v > low) and (v <= high if include_high else v < high or
                                                                 (allow_inf and v == math.inf))
    if not ok:
        raise InvalidParameterError(f"{_where(owner, name)}: expected {what}, got {value!r}")
    return v


def check_choice(owner, name: str, value, choices, *, allow_none: bool = False):
    """``value`` if it is one of ``choices`` (or None when allowed)."""
    if value is None and allow_none:
        return None
    if not isinstance(value, str) or value not in choices:
        raise InvalidParameterError(f"{_where(owner, name)}: expected one of {', '.join(map(str, choices))}"
                                   f"{' or None' if allow_none else ''}, got {value!r}")
    return value


def check_names(owner, name: str, value, known, *, allow_none: bool = False) -> tuple | None:
    """``value`` (an iterable of names) as a tuple, every name one of ``known``."""
    if value is None and allow_none:
        return None
    if isinstance(value, str):
        value = (value,)
    try:
        names = tuple(value)
    except TypeError:
        raise InvalidParameterError(f"{_where(owner, name)}: expected a sequence of names, got {value!r}") from None
    unknown = [n for n in names if n not in known]
    if unknown:
        raise InvalidParameterError(f"{_where(owner, name)}: expected names from {', '.join(known)}, "
                                   f"got unknown name(s) {', '.join(map(repr, unknown))}")
    return names
