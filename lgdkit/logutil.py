"""Logging and progress helpers. Only the CLI configures logging; library code just gets loggers."""

from __future__ import annotations

import logging
import sys

LOG_FORMAT = "%(levelname).1s %(name)s: %(message)s"


class ProgressAwareHandler(logging.StreamHandler):
    """Writes log lines through ``tqdm.write``: while a progress bar is shown, the bar is cleared, the line
    printed and the bar redrawn below it, so a log line never runs into a bar. Without a bar it is a plain
    stderr handler."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            from tqdm import tqdm

            msg = self.format(record)
            stream = self.stream
            if getattr(tqdm, "_instances", None):
                tqdm.write(msg, file=stream)
            else:
                stream.write(msg + self.terminator)
            self.flush()
        except RecursionError:  # as logging.StreamHandler does
            raise
        except Exception:
            self.handleError(record)


def configure_logging(verbosity: int = 0, quiet: bool = False) -> None:
    """Called once by the CLI: WARNING with --quiet, INFO by default, DEBUG with -v."""
    level = logging.WARNING if quiet else (logging.DEBUG if verbosity > 0 else logging.INFO)
    handler = ProgressAwareHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    logging.basicConfig(level=level, handlers=[handler])


def progress(iterable=None, **kwargs):
    """A tqdm progress bar that only shows on a terminal (and never in tests or CI logs)."""
    from tqdm import tqdm

    kwargs.setdefault("disable", not sys.stderr.isatty())
    kwargs.setdefault("dynamic_ncols", True)
    return tqdm(iterable, **kwargs)
