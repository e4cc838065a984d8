"""``invstat criteria``: list the registered criteria with a one-line description."""

from __future__ import annotations

import argparse

HELP = "list the registered criteria (entry-point group invstat.criteria)"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--options", action="store_true", help="also list each criterion's options")


def run(args) -> int:
    from rich.console import Console
    from rich.table import Table

    from ..registry import available_criteria, get_criterion

    table = Table(box=None, show_header=True, header_style="bold")
    table.add_column("criterion")
    table.add_column("description")
    for name in available_criteria():
        cls = get_criterion(name)
        table.add_row(name, cls.description)
        if args.options:
            for opt in cls.option_table():
                table.add_row("", f"  {opt.name} = {opt.default!r}: {opt.doc} ({opt.allowed})")
    Console(soft_wrap=True).print(table)
    return 0
