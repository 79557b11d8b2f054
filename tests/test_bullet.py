"""pybullet's native output (build banner, ``argv[0]=``) never reaches a command's stdout or stderr."""

import json
import subprocess
import sys

import pytest


def run_python(code: str, *args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)


def test_new_client_is_silent_on_both_descriptors():
    res = run_python("from lgdkit.bullet import new_client\n"
                     "c = new_client()\nprint('ok', c.getConnectionInfo()['isConnected'])\nc.disconnect()")
    assert res.returncode == 0, res.stderr
    assert res.stdout == "ok 1\n"
    assert res.stderr == ""


@pytest.mark.parametrize("renderer", ["tiny", "egl"])
def test_data_generate_stdout_is_only_its_json(tmp_path, renderer):
    res = run_python("import sys; from lgdkit.cli import main; sys.exit(main())",
                     "--quiet", "data", "generate", str(tmp_path / "ds"), "--scenes", "2", "--renderer", renderer)
    if "EGL renderer plugin did not load" in res.stderr:
        pytest.skip(res.stderr.strip())
    assert res.returncode == 0, res.stderr
    (line,) = res.stdout.splitlines()
    assert json.loads(line)["scenes_written"] == 2
    assert "pybullet build time" not in res.stderr and "argv[0]" not in res.stderr
    assert res.stderr.startswith("next: lgdkit data show")
