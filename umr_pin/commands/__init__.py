"""Subcommands of the ``umr-pin`` command, one module each.

A command module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
:data:`COMMANDS` lists them in the order ``umr-pin --help`` shows.
"""

COMMANDS: tuple[str, ...] = (
    "demo",
    "retarget",
    "robots",
    "correspondence",
    "export",
    "compare",
    "evaluate",
    "view",
    "batch",
)
