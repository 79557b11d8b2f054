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
