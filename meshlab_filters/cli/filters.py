"""``meshlab-filters filters [NAME]``: the custom filters, or the parameters of one."""
from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("name", nargs="?", help="a filter name")


def run(args) -> int:
    from meshlab_filters.meshlab import registry

    if args.name:
        registry.print_filter_parameter_list(args.name)
    else:
        for spec in registry.filter_specs():
            print(f"{spec.name}\n    {spec.display_name} [{spec.category}]")
    return 0
