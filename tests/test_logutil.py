"""Log lines and progress bars share stderr without running into each other."""

import io
import logging

from tqdm import tqdm

from lgdkit.logutil import LOG_FORMAT, ProgressAwareHandler


def screen_lines(text: str) -> list[str]:
    """What a terminal shows: per line, the text after its last carriage return."""
    return [line.rsplit("\r", 1)[-1] for line in text.split("\n")]


def test_a_log_line_gets_its_own_line_while_a_bar_is_shown():
    stream = io.StringIO()
    handler = ProgressAwareHandler(stream)
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    log = logging.getLogger("lgdkit.test_logutil")
    log.addHandler(handler)
    log.propagate = False
    log.setLevel(logging.INFO)
    try:
        with tqdm(total=10, file=stream, ascii=True, desc="training", mininterval=0) as bar:
            bar.update(4)
            log.info("step 40: val success 0.500")
            bar.update(1)
    finally:
        log.removeHandler(handler)
    lines = screen_lines(stream.getvalue())
    assert "I lgdkit.test_logutil: step 40: val success 0.500" in lines
    assert any(line.startswith("training:  50%") for line in lines)  # the bar was redrawn below it


def test_without_a_bar_it_is_a_plain_stream_handler():
    stream = io.StringIO()
    handler = ProgressAwareHandler(stream)
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    handler.emit(logging.makeLogRecord({"name": "lgdkit.x", "levelname": "WARNING", "msg": "hello"}))
    assert stream.getvalue() == "W lgdkit.x: hello\n"
