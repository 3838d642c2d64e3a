"""Tables for the README, generated from the registry (``python scripts/update_readme.py``)."""
from __future__ import annotations

import re

START, END = "<!-- filters:start -->", "<!-- filters:end -->"


def filter_table() -> str:
    """A Markdown table of every custom filter: name, MeshLab name, parameters, what it does.

    Followed by the deprecated names, if any, and the names they now have.
    """
    from meshlab_filters.meshlab.registry import _format_default, deprecated_names, filter_specs

    rows = ["| filter (`ms.<name>(...)`) | MeshLab name (MLX / menu) | parameters (default) | what it does |",
            "|---|---|---|---|"]
    for s in sorted(filter_specs(), key=lambda s: s.name):
        params = "<br>".join(f"`{p.name}` ({_format_default(p)})" for p in s.params) or "—"
        first = re.split(r"(?<=\.)\s", s.description.strip(), maxsplit=1)[0]
        rows.append(f"| `{s.name}` | {s.display_name} | {params} | {first} |")
    aliases = deprecated_names()
    if aliases:
        rows += ["", "Deprecated names (they still work, with a `DeprecationWarning`; MLX presets use the MeshLab "
                     "names, which did not change): "
                 + ", ".join(f"`{old}` (now `{new}`)" for old, new in sorted(aliases.items())) + "."]
    return "\n".join(rows)


def update_readme_text(text: str) -> str:
    """Replace the generated section of the README text."""
    if START not in text or END not in text:
        raise ValueError(f"README has no {START} ... {END} section")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{START}\n{filter_table()}\n{END}{tail}"
