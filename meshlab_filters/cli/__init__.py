"""The ``meshlab-filters`` command line: one thin module per subcommand.

Every command module has ``add_arguments(parser)`` and ``run(args)``: it
parses its arguments and calls the library; nothing in the library calls back
into the command line. :mod:`~.main` lists the commands
(:data:`~.main.COMMANDS`), builds the parser (a command module that fails to
import is an error) and runs it; :mod:`~.types` and :mod:`~.options` hold the
shared argument types and the options-dataclass flags.

May touch everything in the package. ``main`` and ``build_parser`` below are
the functions, imported at once (:mod:`~.main` imports only the standard
library; the command modules are imported when the parser is built), so that
``meshlab_filters.cli.main`` is always the function, whatever the import order;
the module is ``importlib.import_module("meshlab_filters.cli.main")``.
"""
from meshlab_filters.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
