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
