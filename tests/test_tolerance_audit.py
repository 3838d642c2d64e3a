"""No test checks an angle obtained through ``arccos`` more tightly than ``arccos`` can resolve (issue 13, item 1).

Near 0° ``arccos`` of a cosine turns one rounding error of the cosine into
``sqrt(2 * 1.1e-16)`` rad: ``arccos(1 - 2.2e-16) = 1.2e-6°``. A test asserting
such an angle ``< 1e-6`` degrees passes or fails with the BLAS build and the
CPU (the README's test command failed on a fresh machine this way). Angles
that must be zero up to round-off are measured with ``atan2(|a × b|, a · b)``
(``conftest.precise_angle_deg``, ``conftest.precise_rotation_angle_deg``), accurate
to ~1e-14°; through ``arccos`` (``np.arccos``, the library's
``rotation_angle_degrees`` and the test helpers built on them) a tolerance
must be at least :data:`MIN_ARCCOS_TOLERANCE_DEG`.

The scan is syntactic: calls of ``arccos`` and of functions whose body
calls it (found in every test module, transitively), and the names assigned
from such calls, compared with ``<``, ``<=``, ``pytest.approx(x, abs=)`` (x
near 0° or 180°, where arccos is ill conditioned),
``np.isclose``/``np.allclose``/``assert_allclose(..., atol=)`` against a
literal tolerance.
"""
from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

TESTS = Path(__file__).resolve().parent

#: Functions of the library that return an angle through ``arccos``.
ARCCOS_BASED = {"arccos", "rotation_angle_degrees"}

#: The smallest tolerance (degrees) on an ``arccos`` angle: ~6x the angle of a 4-ulp error of a cosine near 1.
MIN_ARCCOS_TOLERANCE_DEG = 1e-5


def _called_name(call: ast.Call) -> str | None:
    f = call.func
    return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None


def _calls(node) -> set:
    return {_called_name(n) for n in ast.walk(node) if isinstance(n, ast.Call)} - {None}


def _functions(tree) -> dict:
    """Name -> body of every ``def`` and of every ``name = lambda ...`` in a module."""
    out = {}
    for n in ast.walk(tree):
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out[n.name] = n
        elif isinstance(n, ast.Assign) and isinstance(n.value, ast.Lambda):
            for t in n.targets:
                if isinstance(t, ast.Name):
                    out[t.id] = n.value
    return out


def arccos_based_names(trees) -> set:
    """Names of functions that (transitively) return an ``arccos`` angle, across the given modules."""
    calls = {}
    for tree in trees:
        calls.update({name: _calls(body) for name, body in _functions(tree).items()})
    names = set(ARCCOS_BASED)
    while True:
        more = {name for name, called in calls.items() if name not in names and called & names}
        if not more:
            return names
        names |= more


def _literal(node):
    try:
        value = ast.literal_eval(node)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        return None
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def _keyword(call: ast.Call, name: str):
    return next((_literal(k.value) for k in call.keywords if k.arg == name), None)


def tight_arccos_tolerances(source: str, angle_functions: set, filename: str = "<test>") -> list:
    """``(line, tolerance)`` of every check of an ``arccos`` angle tighter than :data:`MIN_ARCCOS_TOLERANCE_DEG`."""
    tree = ast.parse(source, filename)
    found = []
    functions = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    module_code = [n for n in tree.body if not isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]
    for scope in functions + [ast.Module(body=module_code, type_ignores=[])]:
        nodes = list(ast.walk(scope))
        # names assigned from an arccos angle in this scope (tuple unpacking included)
        angle_names = set()
        for n in nodes:
            if isinstance(n, ast.Assign) and _calls(n.value) & angle_functions:
                for t in n.targets:
                    angle_names |= {x.id for x in ast.walk(t) if isinstance(x, ast.Name)}

        def is_angle(expr) -> bool:
            return bool(_calls(expr) & angle_functions) or any(
                isinstance(x, ast.Name) and x.id in angle_names for x in ast.walk(expr))

        for n in nodes:
            if isinstance(n, ast.Compare):
                sides = [n.left, *n.comparators]
                for op, left, right in zip(n.ops, sides[:-1], sides[1:]):
                    if isinstance(op, (ast.Lt, ast.LtE)):
                        angle, tol = left, _literal(right)
                    elif isinstance(op, (ast.Gt, ast.GtE)):
                        angle, tol = right, _literal(left)
                    elif isinstance(op, ast.Eq):
                        approx = next((s for s in (left, right)
                                       if isinstance(s, ast.Call) and _called_name(s) == "approx"), None)
                        angle = right if approx is left else left
                        expected = _literal(approx.args[0]) if approx is not None and approx.args else None
                        # away from 0 and 180 degrees arccos is well conditioned: only checks near them count
                        near_end = expected is not None and not 1.0 <= abs(expected) <= 179.0
                        tol = _keyword(approx, "abs") if near_end else None
                    else:
                        continue
                    if tol is not None and 0 <= tol < MIN_ARCCOS_TOLERANCE_DEG and is_angle(angle):
                        found.append((n.lineno, tol))
            elif isinstance(n, ast.Call) and _called_name(n) in ("isclose", "allclose", "assert_allclose"):
                tol = _keyword(n, "atol")
                if tol is not None and tol < MIN_ARCCOS_TOLERANCE_DEG and any(is_angle(a) for a in n.args[:2]):
                    found.append((n.lineno, tol))
    return sorted(set(found))


def test_the_resolution_of_arccos_near_zero_is_about_1e_6_degrees():
    # the cosines just below 1 are 1 - k 1.1e-16: their arccos angles are 0, 8.5e-7, 1.2e-6, ... degrees
    one_ulp_below = np.nextafter(1.0, 0.0)
    two_ulps_below = np.nextafter(one_ulp_below, 0.0)
    assert np.degrees(np.arccos(one_ulp_below)) == pytest.approx(8.537e-7, rel=1e-3)
    assert np.degrees(np.arccos(two_ulps_below)) == pytest.approx(1.2074e-6, rel=1e-3)   # the fresh machine's failure
    assert np.degrees(np.arccos(1.0 - 8 * 1.1e-16)) < MIN_ARCCOS_TOLERANCE_DEG / 2      # 8 roundings: still below
    a = np.array([0.3, -0.2, 0.9])
    b = a * (1 + 1e-16)
    assert np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)) < 1e-12


def test_the_scan_finds_the_checks_that_failed_on_a_fresh_machine():
    """The three patterns the audit fixed, and their atan2 replacements (not flagged)."""
    before = (
        "def angle_error(T, U):\n"
        "    return rotation_angle_degrees(T[:3, :3] @ U[:3, :3].T)\n"
        "def test_a():\n"
        "    assert np.degrees(np.arccos(np.clip(d @ d_true, -1, 1))) < 1e-6\n"
        "def test_b():\n"
        "    actual, rel = errors_against(reg, R)\n"
        "    assert actual[0] == pytest.approx(0.0, abs=1e-9)\n"
        "def test_c():\n"
        "    assert angle_error(res.transformation, np.eye(4)) < 1e-6\n"
        "    assert 1e-7 > angle_error(res.transformation, np.eye(4))\n"
        "    assert np.allclose(angle_error(T, U), 0, atol=1e-8)\n"
        "    assert angle_error(res.transformation, T) < 0.05\n"           # a method tolerance: fine
        "    assert angle_error(T, U) == pytest.approx(90.0, abs=1e-6)\n"   # arccos is well conditioned at 90°: fine
        "    assert np.linalg.norm(t - t0) < 1e-9\n")                       # not an angle: fine
    helpers = "def errors_against(reg, truth):\n    return [rotation_angle_degrees(r) for r in reg], []\n"
    names = arccos_based_names([ast.parse(before), ast.parse(helpers)])
    assert {"angle_error", "errors_against"} <= names
    assert [line for line, _ in tight_arccos_tolerances(before, names)] == [4, 7, 9, 10, 11]
    after = ("def test_a():\n"
             "    assert precise_angle_deg(b - a, d_true) < 1e-5\n"
             "    assert precise_rotation_angle_deg(reg.rotations[0]['head'] @ R[0].T) < 1e-6\n")
    assert tight_arccos_tolerances(after, names) == []


def test_no_test_checks_an_arccos_angle_below_its_resolution():
    # (this file is left out: its first test shows the resolution with the very pattern)
    files = [p for p in sorted(TESTS.rglob("test_*.py")) if p.name != Path(__file__).name] + [TESTS / "conftest.py"]
    sources = {p: p.read_text(encoding="utf-8") for p in files}
    names = arccos_based_names([ast.parse(s, str(p)) for p, s in sources.items()])
    tight = {p.name: hits for p, s in sources.items() if (hits := tight_arccos_tolerances(s, names, str(p)))}
    assert not tight, (f"angles through arccos checked below {MIN_ARCCOS_TOLERANCE_DEG}° (file: [(line, tolerance)]): "
                       f"{tight}; use conftest.precise_angle_deg / precise_rotation_angle_deg (atan2) "
                       "for exact properties")
