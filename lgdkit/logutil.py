"""Logging and progress helpers. Only the CLI configures logging; library code just gets loggers."""

from __future__ import annotations

import logging
import sys


def configure_logging(verbosity: int = 0, quiet: bool = False) -> None:
    """Called once by the CLI: WARNING with --quiet, INFO by default, DEBUG with -v."""
    level = logging.WARNING if quiet else (logging.DEBUG if verbosity > 0 else logging.INFO)
    logging.basicConfig(level=level, format="%(levelname).1s %(name)s: %(message)s", stream=sys.stderr)


def progress(iterable=None, **kwargs):
    """A tqdm progress bar that only shows on a terminal (and never in tests or CI logs)."""
    from tqdm import tqdm

    kwargs.setdefault("disable", not sys.stderr.isatty())
    kwargs.setdefault("dynamic_ncols", True)
    return tqdm(iterable, **kwargs)
