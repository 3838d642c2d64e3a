"""``meshlab-filters presets``: the shipped MLX presets and their steps."""
from __future__ import annotations


def add_arguments(parser) -> None:
    pass


def run(args) -> int:
    from meshlab_filters.meshlab.mlx import read_preset, shipped_preset_path, shipped_presets

    for name in shipped_presets():
        p = read_preset(name)
        print(f"{name}  ({shipped_preset_path(name)})")
        for s in p.steps:
            print(f"    - {s.name}")
    return 0
