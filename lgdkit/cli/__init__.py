"""The ``lgdkit`` command line: a thin argparse layer over the Python API.

Each verb lives in its own module here with ``register(subparsers)``, which adds the verb's parser and sets
``func`` to a function ``run(args) -> int``. Those functions parse nothing more: they call one API function.
Errors a user can cause (``lgdkit.errors.LgdkitError``) print one line and exit 2; ``--debug`` shows the
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lgdkit", description="Language-driven grasp detection: image + sentence -> grasp -> robot."
    )
    parser.add_argument("--version", action="version", version=f"lgdkit {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    parser.add_argument("--quiet", action="store_true", help="only warnings and errors")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for errors")
    sub = parser.add_subparsers(dest="verb", metavar="COMMAND")
    for verb, module, help_text in VERBS:
        mod = importlib.import_module(f"lgdkit.cli.{module}")
        mod.register(sub, verb, help_text)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from lgdkit.logutil import configure_logging

    configure_logging(args.verbose, args.quiet)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except LgdkitError as err:
        if args.debug:
            raise
        print(f"lgdkit {args.verb}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        logging.getLogger("lgdkit").warning("interrupted")
        return 130
