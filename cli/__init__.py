"""The ``soclab`` command line, the top layer (docs/design.md §8): :mod:`.main` is the
script; every other module adds one group of subcommands through ``add_parser``.
Nothing outside this package imports it.
"""
