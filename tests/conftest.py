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
