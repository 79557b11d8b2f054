"""Logging and progress helpers. Only the CLI configures logging; library code just gets loggers."""

from __future__ import annotations

import logging
import os
import re
import sys
import unicodedata

# ANSI / VT100 escape sequences: CSI (colours, cursor moves), OSC (window titles, links), and two-byte ones.
_ANSI = re.compile(r"\x1b\[[0-?]*[ -/]*[@-~]|\x1b\][^\x07\x1b]*(?:\x07|\x1b\\)?|\x1b[@-Z\\-_]")
_SPACES = re.compile(r"\s+")


def one_line(text: str, limit: int = 2000) -> str:
    """``text`` as one printable line: terminal escape sequences removed, line breaks and tabs made spaces,
    other control and format characters (zero-width, bidi overrides) shown escaped, at most ``limit``
    characters. Every line the CLI writes to stderr (its error line, log and warning lines) goes through it,
    so a file name or message cannot break the line, colour the terminal or hide text."""
    text = _ANSI.sub("", str(text))
    out = []
    for c in text:
        cat = unicodedata.category(c)
        if c in "\n\r\t\v\f" or cat in ("Zl", "Zp"):
            out.append(" ")
        elif cat in ("Cc", "Cf", "Cs", "Co", "Cn"):
            out.append(f"\\x{ord(c):02x}" if ord(c) < 256 else f"\\u{ord(c):04x}")
        else:
            out.append(c)
    line = _SPACES.sub(" ", "".join(out)).strip()
    return line if len(line) <= limit else line[: limit - 3] + "..."


class OneLineFormatter(logging.Formatter):
    """A formatter whose every record is one sanitised line (``one_line``), tracebacks included."""

    def format(self, record: logging.LogRecord) -> str:
        return one_line(super().format(record), limit=10_000)


def _warning_to_log(message, category, filename, lineno, file=None, line=None) -> None:
    # A library's warnings.warn (torch's UserWarnings) becomes one log line instead of two or three.
    logging.getLogger("py.warnings").warning("%s: %s", category.__name__, message)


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
    """Called once by the CLI: WARNING with --quiet, INFO by default, DEBUG with -v. Every line is one
    sanitised line (``OneLineFormatter``); Python warnings are logged; OpenCV logs only errors."""
    import warnings

    level = logging.WARNING if quiet else (logging.DEBUG if verbosity > 0 else logging.INFO)
    handler = ProgressAwareHandler(sys.stderr)
    handler.setFormatter(OneLineFormatter(LOG_FORMAT))
    logging.basicConfig(level=level, handlers=[handler])
    warnings.showwarning = _warning_to_log
    # OpenCV prints "[ WARN:0@0.1] ..." lines straight to stderr; read before cv2 is first imported.
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
    if "cv2" in sys.modules:
        cv2 = sys.modules["cv2"]
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)


def progress(iterable=None, **kwargs):
    """A tqdm progress bar that only shows on a terminal (and never in tests or CI logs)."""
    from tqdm import tqdm

    kwargs.setdefault("disable", not sys.stderr.isatty())
    kwargs.setdefault("dynamic_ncols", True)
    return tqdm(iterable, **kwargs)
