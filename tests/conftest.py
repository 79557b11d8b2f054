import os

# Two xdist workers share CI's 2 cores: one thread each avoids oversubscription.
os.environ.setdefault("OMP_NUM_THREADS", "1")
# Hermetic: lgdkit's cache (features, textures) goes to a folder of this run, never ~/.cache/lgdkit.
import atexit  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402

os.environ["LGDKIT_CACHE"] = tempfile.mkdtemp(prefix="lgdkit-test-cache-")
atexit.register(shutil.rmtree, os.environ["LGDKIT_CACHE"], True)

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
