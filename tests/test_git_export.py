"""scripts/git_export.py: a mirror's files at a commit, written out even when the snapshot lacks some blobs."""

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "git_export.py"


def git(*args, cwd):
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=cwd, check=True,
                          capture_output=True, text=True).stdout.strip()


def run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True)


def test_the_files_of_a_commit_are_written_and_absent_blobs_listed(tmp_path):
    repo = tmp_path / "mirror"
    (repo / "meshes").mkdir(parents=True)
    (repo / "meshes" / "mug.obj").write_text("v 0 0 0\n")
    (repo / "meshes" / "mug.png").write_bytes(b"\x89PNG big texture")
    (repo / "README.md").write_text("first\n")
    git("init", "-q", cwd=repo)
    git("add", ".", cwd=repo)
    git("commit", "-q", "-m", "one", cwd=repo)
    first = git("rev-parse", "HEAD", cwd=repo)
    (repo / "README.md").write_text("second\n")
    git("commit", "-q", "-am", "two", cwd=repo)
    # the snapshot lacks the texture's blob (a loose object: remove its file)
    sha = git("rev-parse", f"{first}:meshes/mug.png", cwd=repo)
    (repo / ".git" / "objects" / sha[:2] / sha[2:]).unlink()

    res = run(repo, first, tmp_path / "out")
    assert res.returncode == 0, res.stderr
    assert "2 files" in res.stdout and "1 absent" in res.stdout
    assert (tmp_path / "out" / "README.md").read_text() == "first\n"  # the commit asked for, not HEAD
    assert (tmp_path / "out" / "meshes" / "mug.obj").read_text() == "v 0 0 0\n"
    assert not (tmp_path / "out" / "meshes" / "mug.png").exists()
    assert (tmp_path / "out.missing").read_text() == "meshes/mug.png\n"


def test_bad_arguments_are_one_line_and_exit_2(tmp_path):
    for args, msg in (((tmp_path, "HEAD", tmp_path / "o"), "is not a git repository"),
                      ((), "usage:")):
        res = run(*args)
        assert res.returncode == 2 and msg in res.stderr and len(res.stderr.strip().splitlines()) == 1
    repo = tmp_path / "r"
    repo.mkdir()
    git("init", "-q", cwd=repo)
    res = run(repo, "deadbeef", tmp_path / "o")
    assert res.returncode == 2 and "has no commit deadbeef" in res.stderr
