"""Write the files of one commit of a local git repository (a mirror) into a folder, skipping absent blobs.

    python scripts/git_export.py REPO COMMIT DEST

REPO: a git directory or a work tree holding one (``.git``); COMMIT: any revision it has. Snapshots of large
repositories often lack some blobs (their biggest textures): ``git clone`` and ``git checkout`` refuse such a
repository, so scripts/get_assets.sh reads the asset sources out of a local mirror with this instead
(``GIT_BASE=DIR``). Every blob the repository has is written under DEST (created; files already there are
replaced); the paths of the absent ones go to ``DEST.missing`` (the asset importer already replaces an absent
texture by a flat colour). Exits 2 with one line when REPO is no repository or lacks COMMIT.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def die(msg: str) -> None:
    print(f"git_export.py: {msg}", file=sys.stderr)
    sys.exit(2)


def git_dir(repo: Path) -> Path:
    for cand in (repo / ".git", repo):
        if (cand / "objects").is_dir() and (cand / "HEAD").is_file():
            return cand
    die(f"{repo} is not a git repository")


def export(repo: Path, commit: str, dest: Path) -> tuple[int, list[str]]:
    """(files written, paths whose blobs are absent)."""
    g = ["git", "--git-dir", str(git_dir(repo))]
    rev = subprocess.run([*g, "rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}"], capture_output=True,
                         text=True)
    if rev.returncode != 0:
        die(f"{repo} has no commit {commit}")
    tree = subprocess.run([*g, "ls-tree", "-r", "-z", rev.stdout.strip()], capture_output=True, check=True).stdout
    entries = []
    for rec in tree.split(b"\0"):
        if not rec:
            continue
        meta, path = rec.split(b"\t", 1)
        mode, kind, sha = meta.split()
        if kind == b"blob" and mode != b"120000":  # symbolic links are not followed
            entries.append((sha.decode(), path.decode()))
    batch = subprocess.Popen([*g, "cat-file", "--batch"], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    written, missing = 0, []
    try:
        for sha, path in entries:
            batch.stdin.write(sha.encode() + b"\n")
            batch.stdin.flush()
            header = batch.stdout.readline().split()
            if len(header) < 3 or header[1] != b"blob":
                missing.append(path)
                continue
            data = batch.stdout.read(int(header[2]))
            batch.stdout.read(1)  # the newline after the content
            out = dest / path
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(data)
            written += 1
    finally:
        batch.stdin.close()
        batch.wait()
    return written, missing


def main() -> None:
    if len(sys.argv) != 4:
        die("usage: " + __doc__.strip().splitlines()[2].strip())
    repo, commit, dest = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3])
    written, missing = export(repo, commit, dest)
    listing = dest.with_name(dest.name + ".missing")
    listing.write_text("".join(p + "\n" for p in missing))
    print(f"{dest}: {written} files from {repo} at {commit}, {len(missing)} absent from the snapshot"
          + (f" (listed in {listing})" if missing else ""))


if __name__ == "__main__":
    main()
