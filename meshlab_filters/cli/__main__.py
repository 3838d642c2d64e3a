"""``python -m meshlab_filters.cli``: the ``meshlab-filters`` command."""
import sys

from meshlab_filters.cli.main import main

sys.exit(main())
