"""``dimopt``: the command line of the numerical core (no ROS graph needed), of the ROS
graph (``dimopt run``), of recordings and of design studies.

Every sub-command prints a human summary, or with ``--json`` one JSON document. A bad
argument is one line ``dimopt: error: <field>=<value>: <reason>`` on stderr and exit
code 2; a run that fails exits 1.
"""
from __future__ import annotations

import sys
from typing import Optional, Sequence

from ..core.errors import DimoptError, InvalidParameterError
from ..core.memory import tune_allocator_unless_disabled
from . import bags, compute, graph, study
from .args import Parser, UsageError, named


def build_parser() -> Parser:
    p = Parser(prog='dimopt', description='Link-length optimisation of a 3R arm '
               '(Cho & Moon 1988) - numerical core and ROS 2 bring-up.')
    sub = p.add_subparsers(dest='command', required=True, parser_class=Parser)
    for family in (compute, graph, bags, study):
        family.add_parsers(sub)
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    tune_allocator_unless_disabled()
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except UsageError as e:
        message = str(e)
    except InvalidParameterError as e:
        message = named(e)
    except DimoptError as e:
        message = str(e)
    except OSError as e:
        message = f'{e.filename or ""}: {e.strerror or e}'.lstrip(': ')
    print(f'dimopt: error: {" ".join(message.split())}', file=sys.stderr)
    return 2


if __name__ == '__main__':
    sys.exit(main())
