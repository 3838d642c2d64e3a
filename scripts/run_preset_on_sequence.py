#!/usr/bin/env python3
"""Run an MLX preset on every frame of a folder: ``meshlab-filters run-preset`` as a script.

Usage: python scripts/run_preset_on_sequence.py PRESET FRAMES_DIR --out OUT [--force]
"""
import sys

from meshlab_filters.cli.main import main

if __name__ == "__main__":
    sys.exit(main(["run-preset", *sys.argv[1:]]))
