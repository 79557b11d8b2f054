import pytest

from lgdkit.cli import VERBS, main


def test_help_lists_every_verb(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for verb in ["detect", "train", "eval", "export", "data", "calibrate", "grasp", "bench"]:
        assert verb in out
    assert len(VERBS) == 8


def test_user_error_is_one_line_exit_2(capsys, tmp_path):
    # A verb given a missing input must fail with one line on stderr and exit 2, no traceback.
    rc = main(["data", "stats", str(tmp_path / "missing")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "Traceback" not in err


def test_cli_reference_matches_the_parsers():
    from pathlib import Path

    from lgdkit.cli.docgen import render

    doc = Path(__file__).resolve().parent.parent / "docs" / "cli.md"
    assert doc.read_text() == render(), "docs/cli.md is stale: python -m lgdkit.cli.docgen > docs/cli.md"


def test_global_flags_after_the_verb(capsys, tmp_path):
    # --debug after the verb is taken (the error then raises instead of printing one line) ...
    with pytest.raises(Exception, match="missing"):
        main(["data", "stats", str(tmp_path / "missing"), "--debug"])
    # ... and so are --quiet and -v, at any depth (data stats is two levels down)
    assert main(["data", "stats", str(tmp_path / "missing"), "--quiet", "-v"]) == 2
    assert "unrecognized" not in capsys.readouterr().err
    # a flag before the verb is not reset by the verb's parser
    from lgdkit.cli import build_parser

    args = build_parser().parse_args(["--debug", "-v", "data", "stats", "x"])
    assert args.debug is True and args.verbose == 1 and args.quiet is False


@pytest.mark.parametrize("argv, hint", [
    (["detect", "a.png", "grasp it", "--topk", "3"], "did you mean --top-k?"),
    (["detect", "a.png", "grasp it", "--atention"], "did you mean --attention?"),
    (["bench", "latency", "--runs=3", "--thraeds"], "did you mean --threads?"),
    (["detct", "a.png"], "did you mean detect?"),
    (["data", "genrate", "out"], "did you mean generate?"),
])
def test_typos_get_the_nearest_option(capsys, argv, hint):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert hint in err


def test_no_suggestion_for_a_far_word(capsys):
    with pytest.raises(SystemExit):
        main(["bench", "latency", "--bogus"])
    err = capsys.readouterr().err
    assert "unrecognized arguments: --bogus" in err and "did you mean" not in err
    assert err.splitlines()[0].startswith("usage: lgdkit bench latency")  # the verb's own usage


def test_run_folders_are_numbered(tmp_path):
    from lgdkit.runs import latest_run_dir, next_run_dir

    assert next_run_dir("train", "lgd", tmp_path) == tmp_path / "train" / "lgd"
    assert latest_run_dir("train", "lgd", tmp_path) is None
    (tmp_path / "train" / "lgd").mkdir(parents=True)
    assert next_run_dir("train", "lgd", tmp_path) == tmp_path / "train" / "lgd2"
    for name in ("lgd2", "lgd10", "lgd_ranked", "lgd05"):  # only lgd<N> counts
        (tmp_path / "train" / name).mkdir()
    assert next_run_dir("train", "lgd", tmp_path) == tmp_path / "train" / "lgd11"
    assert latest_run_dir("train", "lgd", tmp_path) == tmp_path / "train" / "lgd10"


def test_every_option_of_every_command_has_help():
    import argparse

    from lgdkit.cli import build_parser

    missing = []

    def walk(parser, name):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    walk(sub, f"{name} {sub_name}")
            elif not action.help:
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")

    walk(build_parser(), "lgdkit")
    assert not missing, missing


NOISY_VERB = r'''
import sys, warnings
import lgdkit.cli.detect as verb
from lgdkit.cli import main
from lgdkit.errors import InputError

def run(args):
    import cv2
    cv2.imread("/no/such/file.png")  # OpenCV would print a "[ WARN:0@...]" line
    warnings.warn("a torch-style warning\nwith a second line", UserWarning)
    raise InputError("bad name '\x1b[31mred\x1b[0m'\nsecond line\r\tend \u202eevil")

verb.run = run
sys.exit(main(["detect", "x.png", "grasp it"]))
'''


def test_every_stderr_line_is_one_sanitised_line():
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", NOISY_VERB], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert lines[-1] == r"lgdkit detect: error: bad name 'red' second line end \u202eevil"
    assert lines[:-1] == ["W py.warnings: UserWarning: a torch-style warning with a second line"]
    assert "\x1b" not in proc.stderr and "WARN:" not in proc.stderr


def test_one_line_keeps_ordinary_text():
    from lgdkit.logutil import one_line

    for text in ("grasp the mug by its handle", "Zürich 東京 ☕ (x=1.5, y=-2)", "a" * 100):
        assert one_line(text) == text
    assert one_line("x" * 5000).endswith("...") and len(one_line("x" * 5000)) == 2000
