import os

# Two xdist workers share CI's 2 cores: one thread each avoids oversubscription.
os.environ.setdefault("OMP_NUM_THREADS", "1")
# Hermetic: lgdkit's cache (features, textures) goes to a folder of this run, never ~/.cache/lgdkit.
import atexit  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402

os.environ["LGDKIT_CACHE"] = tempfile.mkdtemp(prefix="lgdkit-test-cache-")
atexit.register(shutil.rmtree, os.environ["LGDKIT_CACHE"], True)

import fcntl  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def _torch_threads():
    try:
        import torch
    except ImportError:  # pragma: no cover
        yield
        return
    torch.set_num_threads(1)
    yield


@pytest.fixture
def deadline():
    """``with deadline(seconds):`` fails the test (instead of hanging the suite) when the block overruns, e.g. a
    read that blocks on a FIFO or a check that takes exponential time (SIGALRM; the main thread only)."""
    import contextlib
    import signal

    @contextlib.contextmanager
    def limit(seconds: float):
        def overrun(signum, frame):
            raise TimeoutError(f"took more than {seconds} s")

        old = signal.signal(signal.SIGALRM, overrun)
        signal.setitimer(signal.ITIMER_REAL, seconds)
        try:
            yield
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)

    return limit


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    """A checkpoint directory of the tiny preset (seeded), written once per test module."""
    import torch

    from lgdkit.model.config import make_config
    from lgdkit.model.io import write_model_dir
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    d = tmp_path_factory.mktemp("m") / "ckpt"
    write_model_dir(LGD(make_config("tiny")), d)
    return d


EXPORT_DIR = Path(__file__).resolve().parents[1] / "export"
COMPILERS = ("c++", "g++", "clang++")


@pytest.fixture(scope="session")
def runner(tmp_path_factory) -> Path:
    """Configure and build export/ once per test session, in the session's tmp folder.

    Under pytest-xdist the workers share one build (in the folder above theirs, under a file lock), so the
    20-40 s compile happens once however the tests are spread.
    """
    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed: the C++ runner cannot be built here")
    if not any(shutil.which(c) for c in COMPILERS):
        pytest.skip("no C++ compiler (c++, g++ or clang++) is installed: the C++ runner cannot be built here")
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent
    build = root / "lgd_runner_build"
    with open(root / "lgd_runner_build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (build / "BUILT").is_file():
            _build(build)
            (build / "BUILT").write_text("ok\n")
    exe = build / "lgd_runner"
    assert exe.is_file()
    return exe


def _build(build: Path) -> None:
    gen = ["-G", "Ninja"] if shutil.which("ninja") else []
    env = dict(os.environ, CMAKE_BUILD_PARALLEL_LEVEL="2")
    steps = [
        ["cmake", "-S", str(EXPORT_DIR), "-B", str(build), *gen, "-DCMAKE_BUILD_TYPE=Release",
         f"-DPython3_EXECUTABLE={sys.executable}"],
        ["cmake", "--build", str(build)],
    ]
    for cmd in steps:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
        if res.returncode != 0:
            pytest.fail(f"{' '.join(cmd)} failed:\n{(res.stdout + res.stderr)[-4000:]}")
