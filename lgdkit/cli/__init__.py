"""The ``lgdkit`` command line: a thin argparse layer over the Python API.

Each verb lives in its own module here with ``register(subparsers)``, which adds the verb's parser and sets
``func`` to a function ``run(args) -> int``. Those functions parse nothing more: they call one API function.
Errors a user can cause (``lgdkit.errors.LgdkitError``) print one line and exit 2; ``--debug`` shows the
traceback.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import logging
import re
import sys

from lgdkit import __version__
from lgdkit.errors import LgdkitError

# (verb, module, one-line help). Order is the order `lgdkit --help` lists them.
VERBS = [
    ("detect", "detect", "grasps for a prompt on an image, folder, video or camera"),
    ("train", "train", "train an LGD model (one machine, or many under torchrun)"),
    ("eval", "evaluate", "evaluate a model: seen / unseen / harmonic mean"),
    ("export", "export", "write a self-contained TorchScript artifact, checked against the eager model"),
    ("data", "data", "generate, show and summarise datasets"),
    ("calibrate", "calibrate", "camera intrinsics and camera-robot (hand-eye) calibration"),
    ("grasp", "grasp", "the whole grasp loop on a robot backend (pybullet sim by default)"),
    ("bench", "bench", "benchmarks: latency, sim grasping, training throughput"),
]


GLOBAL_FLAGS = (
    (("-v", "--verbose"), dict(action="count", help="more log output")),
    (("--quiet",), dict(action="store_true", help="only warnings and errors")),
    (("--debug",), dict(action="store_true", help="show tracebacks for errors")),
)
"""Flags every verb takes, before or after it (``lgdkit detect img.png "..." --debug``)."""


class Parser(argparse.ArgumentParser):
    """argparse with a "did you mean" for mistyped options and choices (difflib, as ultralytics does)."""

    def error(self, message: str):
        m = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)$", message)
        if m:
            choices = re.findall(r"'([^']*)'", m.group(2))
            message += _did_you_mean(m.group(1), choices)
        super().error(message)

    def option_strings(self) -> list[str]:
        return [s for a in self._actions for s in a.option_strings if s.startswith("--")]


def _did_you_mean(word: str, candidates: list[str]) -> str:
    bare = {c.lstrip("-"): c for c in candidates}  # "--topk" ~ "--top-k": compare without the dashes
    close = difflib.get_close_matches(word.lstrip("-"), list(bare), n=1, cutoff=0.7)
    return f"; did you mean {bare[close[0]]}?" if close else ""


def _add_global_flags(parser: argparse.ArgumentParser, top: bool) -> None:
    """Add GLOBAL_FLAGS to ``parser`` and every parser below it. Below the top they default to SUPPRESS, so a
    flag given before the verb is not reset by the verb's parser."""
    if not top:
        g = parser.add_argument_group("global options (also accepted before the command)")
        for flags, kw in GLOBAL_FLAGS:
            g.add_argument(*flags, default=argparse.SUPPRESS, **kw)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _add_global_flags(sub, top=False)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="lgdkit", description="Language-driven grasp detection: image + sentence -> grasp -> robot."
    )
    parser.add_argument("--version", action="version", version=f"lgdkit {__version__}")
    for flags, kw in GLOBAL_FLAGS:
        parser.add_argument(*flags, default=0 if kw["action"] == "count" else False, **kw)
    sub = parser.add_subparsers(dest="verb", metavar="COMMAND")
    for verb, module, help_text in VERBS:
        mod = importlib.import_module(f"lgdkit.cli.{module}")
        mod.register(sub, verb, help_text)
    _add_global_flags(parser, top=True)
    return parser


def _deepest_parser(parser: argparse.ArgumentParser, args) -> argparse.ArgumentParser:
    """The parser of the (sub)command ``args`` selected, e.g. the one of ``lgdkit bench latency``."""
    while True:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        name = getattr(args, subs[0].dest, None) if subs else None
        if name is None or name not in subs[0].choices:
            return parser
        parser = subs[0].choices[name]


def _parse(parser: argparse.ArgumentParser, argv):
    args, extra = parser.parse_known_args(argv)
    if extra:
        target = _deepest_parser(parser, args)
        hint = ""
        for token in extra:
            if token.startswith("--"):
                hint = _did_you_mean(token.split("=", 1)[0], target.option_strings())
                if hint:
                    break
        target.error(f"unrecognized arguments: {' '.join(extra)}{hint}")
    return args


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = _parse(parser, argv)
    from lgdkit.logutil import configure_logging, one_line

    configure_logging(args.verbose, args.quiet)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except LgdkitError as err:
        if args.debug:
            raise
        print(one_line(f"lgdkit {args.verb}: error: {err}"), file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        logging.getLogger("lgdkit").warning("interrupted")
        return 130
