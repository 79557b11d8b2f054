"""`lgdkit eval`."""

from lgdkit.cli._common import not_available


def register(sub, verb: str, help_text: str) -> None:
    p = sub.add_parser(verb, help=help_text, description=help_text)
    p.set_defaults(func=not_available(verb, "issue 3"))
