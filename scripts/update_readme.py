#!/usr/bin/env python3
"""Regenerate the filter table of README.md from the registry."""
from pathlib import Path

from meshlab_filters.meshlab.docs_tables import update_readme_text

readme = Path(__file__).resolve().parent.parent / "README.md"
readme.write_text(update_readme_text(readme.read_text(encoding="utf-8")), encoding="utf-8")
print(f"updated {readme}")
