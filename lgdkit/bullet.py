"""The one place lgdkit imports pybullet and opens its clients, with its native chatter silenced.

pybullet writes from C, past Python's ``sys.stdout``: a build banner on stderr when the module is first
imported ("pybullet build time: ...") and ``argv[0]=`` on stdout when a client connects. A command's stdout
carries only its output (JSON lines), so both go to /dev/null here, by redirecting file descriptors 1 and 2
around the import and the connect. Everything else pybullet prints (warnings on loading a broken URDF) stays.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys


@contextlib.contextmanager
def quiet_fds(stdout: bool = True, stderr: bool = True):
    """Send C-level writes to file descriptors 1 and/or 2 to /dev/null while the block runs.

    A no-op for a stream that has no file descriptor (pytest's capture, a notebook)."""
    fds = []
    for want, stream in ((stdout, sys.stdout), (stderr, sys.stderr)):
        if not want:
            continue
        try:
            fd = stream.fileno()
        except (AttributeError, ValueError, OSError):
            continue
        stream.flush()
        fds.append(fd)
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "w") as devnull:
            for fd in fds:
                os.dup2(devnull.fileno(), fd)
            try:
                yield
            finally:
                with contextlib.suppress(Exception):
                    ctypes.CDLL(None).fflush(None)  # flush C buffers while they still point at /dev/null
                for fd, s in zip(fds, saved, strict=True):
                    os.dup2(s, fd)
    finally:
        for s in saved:
            os.close(s)


def import_pybullet():
    """``pybullet``, imported without its build banner."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    with quiet_fds():
        import pybullet
    return pybullet


def new_client(gui: bool = False):
    """A private ``BulletClient`` (DIRECT, or GUI with ``gui``), opened without pybullet's native output.

    Every pybullet client lgdkit creates comes from here (never the implicit global one)."""
    p = import_pybullet()
    from pybullet_utils.bullet_client import BulletClient

    with quiet_fds():
        return BulletClient(connection_mode=p.GUI if gui else p.DIRECT)
