"""The Ray engine of ``lgdkit data generate --engine ray``: same scenes as the local engine, on a local Ray."""

import sys
from pathlib import Path

import pytest

from lgdkit.data.synthetic import generate_dataset
from lgdkit.errors import InputError, NotAvailableError

SEED = 2


def _files(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "info.json"}


def test_without_ray_the_engine_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(NotAvailableError, match=r"^--engine ray needs Ray: pip install 'lgdkit\[ray\]'"):
        generate_dataset(tmp_path / "d", 2, seed=SEED, size=64, progress=False, engine="ray")
    with pytest.raises(InputError, match="Unknown engine 'dask'"):
        generate_dataset(tmp_path / "d", 2, seed=SEED, size=64, progress=False, engine="dask")


@pytest.mark.slow
def test_ray_tasks_write_the_local_engines_dataset_and_resume(tmp_path, monkeypatch):
    pytest.importorskip("ray", reason="ray is not installed (the lgdkit[ray] extra): `make test-ray` runs this")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)  # a local Ray of 2 CPUs
    generate_dataset(tmp_path / "local", 5, seed=SEED, size=64, progress=False)
    s = generate_dataset(tmp_path / "ray", 3, seed=SEED, size=64, progress=False, engine="ray", workers=2)
    assert s["scenes_written"] == 3 and s["engine"] == "ray"
    # resumed (and sharded) on Ray: only the missing scenes of the shard are computed
    s = generate_dataset(tmp_path / "ray", 5, seed=SEED, size=64, progress=False, engine="ray", workers=2)
    assert s["scenes_written"] == 2
    assert _files(tmp_path / "ray") == _files(tmp_path / "local")
    generate_dataset(tmp_path / "rs", 5, seed=SEED, size=64, progress=False, engine="ray", workers=2, shard="1/2")
    assert sorted(p.name for p in (tmp_path / "rs" / "images").iterdir()) == ["0000001.png", "0000003.png"]
    assert (tmp_path / "rs" / "images" / "0000003.png").read_bytes() == \
        (tmp_path / "local" / "images" / "0000003.png").read_bytes()


def test_an_unreachable_ray_address_is_one_line_not_minutes_of_retries(tmp_path, monkeypatch):
    import socket

    pytest.importorskip("ray", reason="ray is not installed (the lgdkit[ray] extra): `make test-ray` runs this")
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("RAY_ADDRESS", f"ray://127.0.0.1:{port}")
    said = rf"^Cannot reach the Ray cluster at RAY_ADDRESS=ray://127.0.0.1:{port} \(.*\); start it or unset"
    with pytest.raises(NotAvailableError, match=said):
        generate_dataset(tmp_path / "d", 2, seed=SEED, size=64, progress=False, engine="ray")
