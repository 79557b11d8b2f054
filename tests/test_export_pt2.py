"""The AOTInductor export (``lgdkit export --format pt2``): manifest and error paths in the default suite (no
compile: a package with stand-in programs), and one compile test of the tiny preset under the ``aoti`` marker
(``make test-aoti``)."""

import json
import zipfile

import numpy as np
import pytest
import torch

from lgdkit import __version__, load_model
from lgdkit.errors import InputError, ModelFileError, NotAvailableError
from lgdkit.export_pt2 import FORMAT, export_pt2, read_manifest
from lgdkit.model.config import make_config


def _vocab() -> list:
    return ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "grasp", "the", "red", "mug", "block", "##s"]


def write_package(path, samples=4, steps=3, programs=("query", "text"), export_extra=None, files=None):
    """A PT2-shaped zip with lgdkit's manifest and placeholder program entries (what ``read_manifest`` reads;
    the programs themselves are stood in for by ``fake_runners``)."""
    cfg = make_config("tiny", samples=samples, steps=steps)
    export = {"format": FORMAT, "programs": sorted(programs), "steps": steps, "samples": samples, "sampler": "ddim",
              "model": "tiny", "image_size": cfg.image_size, "grid": cfg.image_size // 8, "precision": "fp32",
              "threads": 2, "freezing": True, "text_max_len": cfg.text_max_len, "lowercase": True,
              "torch_version": torch.__version__, **(export_extra or {})}
    entries = {"config.json": json.dumps(cfg.to_dict()), "export.json": json.dumps(export),
               "vocab.txt": "\n".join(_vocab()), "lgdkit_version.txt": __version__}
    entries.update(files or {})
    with zipfile.ZipFile(path, "w") as zf:
        for name, text in entries.items():
            if text is not None:
                zf.writestr(f"lgd/extra/{name}", text)
        for p in programs:
            zf.writestr(f"lgd/data/aotinductor/{p}/{p}.wrapper.so", b"\0")
    return path


class FakeRunners:
    """Stand-ins for the compiled programs with their signatures; count the text program's calls."""

    def __init__(self, samples=4, grid=8):
        self.text_calls = 0
        self.samples, self.grid = samples, grid

    def text(self, ids):
        self.text_calls += 1
        assert ids.dtype == torch.int64 and ids.shape[0] == 1
        return [torch.zeros(1, ids.shape[1], 384)]

    def query(self, image, tokens, mask, seed):
        assert image.dtype == torch.uint8 and image.shape == (1, 3, 64, 64) and seed.dtype == torch.int64
        g = torch.tensor([[32.0, 32.0, 10.0, 4.0, 0.1, 0.9]]).repeat(self.samples, 1)
        g[:, 5] -= torch.arange(self.samples) * 0.1
        return [g, torch.full((self.grid * self.grid,), 1.0 / self.grid ** 2)]


@pytest.fixture()
def fake_load(monkeypatch):
    """``load_pt2`` replaced by one that returns ``FakeRunners`` (no compiled code in the default suite)."""
    import lgdkit.export_pt2 as pt2

    runners = FakeRunners()

    class Contents:
        aoti_runners = {"text": runners.text, "query": runners.query}

    monkeypatch.setattr(pt2, "_archive_api", lambda: (None, lambda path: Contents()))
    return runners


def test_manifest_is_read_without_loading_the_programs(tmp_path):
    meta = read_manifest(write_package(tmp_path / "m.pt2"))
    assert meta["export"]["format"] == FORMAT and meta["export"]["samples"] == 4
    assert meta["vocab"][:4] == ["[PAD]", "[UNK]", "[CLS]", "[SEP]"] and meta["config"]["image_size"] == 64


@pytest.mark.parametrize("kind, message", [
    ("missing", "not found"),
    ("garbage", "not a PT2 package"),
    ("truncated", "not a PT2 package"),
    ("foreign", "not an lgdkit pt2 export"),
    ("other_format", "not of format"),
    ("no_program", "lacks the compiled program"),
    ("bad_samples", "export.json inside"),
    ("no_vocab", "no tokenizer vocabulary"),
])
def test_corrupt_or_foreign_pt2_is_one_line(kind, message, tmp_path):
    path = tmp_path / "x.pt2"
    if kind == "garbage":
        path.write_bytes(b"garbage" * 10)
    elif kind == "truncated":
        write_package(path)
        path.write_bytes(path.read_bytes()[:100])
    elif kind == "foreign":
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("model/data/aotinductor/model/model.so", b"\0")
    elif kind == "other_format":
        write_package(path, export_extra={"format": "something-else/9"})
    elif kind == "no_program":
        write_package(path, programs=("query",), export_extra={"programs": ["query", "text"]})
    elif kind == "bad_samples":
        write_package(path, export_extra={"samples": -3})
    elif kind == "no_vocab":
        write_package(path, files={"vocab.txt": ""})
    with pytest.raises(ModelFileError, match=message) as err:
        read_manifest(path)
    assert "\n" not in str(err.value)


def test_a_package_whose_programs_do_not_load_is_one_line(tmp_path, monkeypatch):
    import lgdkit.export_pt2 as pt2

    def broken(path):
        raise RuntimeError("Error in dlopen: undefined symbol _ZN3c10\nmore lines")

    monkeypatch.setattr(pt2, "_archive_api", lambda: (None, broken))
    with pytest.raises(ModelFileError, match="do not load .*undefined symbol") as err:
        load_model(str(write_package(tmp_path / "m.pt2")))
    assert "\n" not in str(err.value)


def test_predictor_caches_the_prompt_and_refuses_other_sampler_settings(tmp_path, fake_load):
    m = load_model(str(write_package(tmp_path / "m.pt2")))
    img = np.zeros((48, 96, 3), np.uint8)  # letterboxed to 64: scale 2/3, pad_y 16
    p1 = m.predict(img, "grasp the red mug", seed=3)
    m.predict(img, "grasp the red mug", seed=4)
    assert fake_load.text_calls == 1 and "grasp the red mug" in m.prompt_cache
    m.predict(img, "grasp the block")
    assert fake_load.text_calls == 2
    assert p1.grasps.shape == (4, 6) and p1.attention.shape == (48, 96)
    assert np.allclose(p1.grasps[0, :4], [48.0, 24.0, 15.0, 6.0])  # original pixels of the model's (32, 32, 10, 4)
    assert list(p1.grasps[:, 5]) == sorted(p1.grasps[:, 5], reverse=True)
    assert len(m.predict(img, "grasp the mug", top_k=2).grasps) == 2
    for kw, flag in [({"samples": 8}, "--samples 4"), ({"steps": 10}, "--steps 3"),
                     ({"sampler": "ddpm"}, "--sampler ddim")]:
        with pytest.raises(InputError, match=f"exported with {flag}"):
            m.predict(img, "grasp the mug", **kw)
    with pytest.raises(InputError, match="uint8 RGB"):
        m.predict(np.zeros((8, 8), np.uint8), "grasp the mug")
    with pytest.raises(InputError, match="no word"):
        m.predict(img, "\u200b\u200b")


def test_cli_detect_with_other_samples_is_one_line_and_works_otherwise(tmp_path, fake_load, capfd):
    import cv2

    from lgdkit.cli import main

    pkg = str(write_package(tmp_path / "m.pt2"))
    cv2.imwrite(str(tmp_path / "img.png"), np.full((40, 40, 3), 127, np.uint8))
    assert main(["detect", str(tmp_path / "img.png"), "grasp the mug", "--model", pkg, "--json"]) == 0
    out = json.loads(capfd.readouterr().out.strip().splitlines()[-1])
    assert len(out["grasps"]) == 4 and out["model"] == pkg
    rc = main(["detect", str(tmp_path / "img.png"), "grasp the mug", "--model", pkg, "--samples", "7"])
    err = capfd.readouterr().err
    assert rc == 2 and err.strip().count("\n") == 0 and "exported with --samples 4" in err


def test_bench_latency_times_exports_side_by_side(tmp_path, fake_load):
    from lgdkit.bench import bench_exports

    pkg = str(write_package(tmp_path / "m.pt2"))
    r = bench_exports([pkg, pkg], runs=2, warmup=0, threads=1, show_progress=False, runner=None)
    assert [e["format"] for e in r["exports"]] == ["pt2", "pt2"] and r["runs"] == 2
    assert r["cpp_runner_note"] == "not asked for (runner None)" and r["exports"][0]["cpp_runner"] is None
    assert all(e["cached prompt"]["p50_ms"] >= 0 and e["prompt each call"]["p95_ms"] >= 0 for e in r["exports"])
    with pytest.raises(InputError, match=r"\.ts / \.pt2 files"):
        bench_exports([pkg, str(tmp_path)])


def test_cli_bench_latency_of_exports_takes_the_runner_option(tmp_path, fake_load, capfd):
    from lgdkit.cli import main

    pkg = str(write_package(tmp_path / "m.pt2"))
    assert main(["bench", "latency", "--model", pkg, "--runs", "1", "--warmup", "0", "--runner", "none",
                 "--json"]) == 0
    r = json.loads(capfd.readouterr().out)
    assert r["cpp_runner_note"] == "not asked for (runner None)" and r["exports"][0]["cpp_runner"] is None
    assert main(["bench", "latency", "--model", pkg, "--runner", str(tmp_path / "nope")]) == 2
    assert "--runner" in capfd.readouterr().err


def test_eval_reports_the_exports_precision_and_load_warns_of_other_threads_and_torch(tmp_path, fake_load, caplog):
    from lgdkit.data.synthetic import generate_dataset
    from lgdkit.evaluate import evaluate

    pkg = str(write_package(tmp_path / "m.pt2", export_extra={"precision": "bf16", "threads": 3,
                                                              "torch_version": "2.0.0"}))
    with caplog.at_level("WARNING", logger="lgdkit.export_pt2"):
        m = load_model(pkg)
    assert m.precision == "bf16"
    assert f"compiled for 3 threads; this process runs {torch.get_num_threads()}" in caplog.text
    assert f"compiled with torch 2.0.0; this is torch {torch.__version__}" in caplog.text
    generate_dataset(tmp_path / "d", 2, seed=1, size=64, progress=False)
    res = evaluate(m, str(tmp_path / "d"), show_progress=False)
    assert res["precision"] == "bf16" and res["per_query"] and res["n_seen"] + res["n_unseen"] > 0
    with pytest.raises(InputError, match="is an export"):
        evaluate(m, str(tmp_path / "d"), precision="int8", show_progress=False)


def test_no_cxx_compiler_is_one_line_before_the_model_loads(tiny_ckpt, tmp_path, monkeypatch, capfd):
    import contextlib
    import sys

    from lgdkit.cli import main

    monkeypatch.setenv("CXX", "/nonexistent/g++")
    config = sys.modules.get("torch._inductor.config")  # Inductor loaded: its setting is what the check reads (its
    # own patch() sets and restores it; pytest's monkeypatch cannot undo an attribute of its config proxies)
    with config.patch({"cpp.cxx": ("/nonexistent/g++",)}) if config is not None else contextlib.nullcontext():
        rc = main(["export", "--format", "pt2", "--model", str(tiny_ckpt), "--out", str(tmp_path / "m.pt2")])
    err = capfd.readouterr().err
    assert rc == 2 and "no C++ compiler found (/nonexistent/g++" in err and err.strip().count("\n") == 0
    assert "Traceback" not in err and not (tmp_path / "m.pt2").exists()


def test_torch_without_aoti_is_one_line(tmp_path, monkeypatch):
    import contextlib
    import shutil
    import sys

    monkeypatch.setenv("CXX", shutil.which("true") or "/bin/true")  # the compiler check passes
    config = sys.modules.get("torch._inductor.config")  # loaded by an earlier test: its own patch() sets and
    # restores cpp.cxx (pytest's monkeypatch cannot undo an attribute of Inductor's config proxies)
    with config.patch({"cpp.cxx": (shutil.which("true"),)}) if config is not None else contextlib.nullcontext():
        monkeypatch.setitem(sys.modules, "torch._inductor", None)  # a torch without Inductor: its import fails
        with pytest.raises(NotAvailableError, match="no AOTInductor"):
            export_pt2("default", tmp_path / "m.pt2")
    monkeypatch.setitem(sys.modules, "torch.export.pt2_archive._package", None)
    with pytest.raises(NotAvailableError, match="cannot read or write AOTInductor packages"):
        load_model(str(write_package(tmp_path / "m.pt2")))


@pytest.mark.parametrize("kw, message", [
    ({"precision": "int8"}, "takes --precision fp32 or bf16"),
    ({"sampler": "ddpm"}, "DDIM sampler only"),
    ({"out": "m.ts"}, "ending in .pt2"),
    ({"threads": 0}, "--threads must be at least 1"),
    ({"samples": 0}, "samples"),
])
def test_bad_pt2_export_arguments_are_refused_before_the_work(kw, message, tiny_ckpt, tmp_path):
    kw = {"out": tmp_path / "m.pt2", **kw}
    if not str(kw["out"]).startswith(str(tmp_path)):
        kw["out"] = tmp_path / kw["out"]
    with pytest.raises(InputError, match=message):
        export_pt2(str(tiny_ckpt), **kw)


def test_ts_options_are_told_apart_from_pt2_ones(tiny_ckpt, tmp_path, capfd):
    from lgdkit.cli import main

    rc = main(["export", "--model", str(tiny_ckpt), "--out", str(tmp_path / "m.pt2")])
    assert rc == 2 and "--format pt2" in capfd.readouterr().err
    rc = main(["export", "--model", str(tiny_ckpt), "--out", str(tmp_path / "m.ts"), "--threads", "2"])
    assert rc == 2 and "--threads is a setting of --format pt2" in capfd.readouterr().err


@pytest.fixture(scope="module")
def tiny_pt2(tiny_ckpt, tmp_path_factory):
    """The tiny preset compiled to a pt2 package by `lgdkit export --format pt2 --json` (minutes): (path, report)."""
    import contextlib
    import io

    from lgdkit.cli import main

    out = tmp_path_factory.mktemp("pt2") / "lgd.pt2"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["export", "--format", "pt2", "--model", str(tiny_ckpt), "--out", str(out), "--steps", "3",
                     "--samples", "4", "--threads", "2", "--json"]) == 0
    return out, json.loads(printed.getvalue().strip().splitlines()[-1])


@pytest.mark.aoti
def test_pt2_export_compiles_reloads_and_matches_eager(tiny_ckpt, tiny_pt2):
    """The tiny preset compiled to a pt2 package: its self-check, then predict through lgdkit.load_model on
    images of other sizes and prompts of other lengths (one program for all), against the eager model."""
    out, rep = tiny_pt2
    assert rep["format"] == "pt2" and rep["max_abs_diff"] <= rep["tolerance"] == 0.01
    assert set(rep["compile_s"]) == {"text", "query"} and rep["threads"] == 2 and out.is_file()
    assert not [p for p in out.parent.iterdir() if p.name.endswith(".tmp.pt2")]
    meta = read_manifest(out)["export"]
    assert (meta["samples"], meta["steps"], meta["sampler"], meta["freezing"]) == (4, 3, "ddim", True)

    eager = load_model(tiny_ckpt)
    pkg = load_model(str(out))
    rng = np.random.default_rng(0)
    for shape, prompt, seed in [((50, 80, 3), "grasp the green mug", 5),
                                ((120, 40, 3), "pick up the small red block on the left side of the table", 6)]:
        img = rng.integers(0, 256, shape, dtype=np.uint8)
        want = eager.predict(img, prompt, samples=4, steps=3, seed=seed)
        got = pkg.predict(img, prompt, seed=seed)
        from lgdkit.export import grasp_set_distance

        assert grasp_set_distance(got.grasps, want.grasps) < 1e-2
        assert np.abs(got.attention - want.attention).max() < 1e-4
    other = pkg.predict(img, prompt, seed=seed + 1).grasps
    assert grasp_set_distance(other, got.grasps) > 1e-2  # the seed is an input of the program, not a constant
    with pytest.raises(InputError, match="exported with --steps 3"):
        pkg.predict(img, prompt, steps=5)


@pytest.mark.aoti
@pytest.mark.slow
def test_cpp_runner_prints_what_the_pt2_package_gives_python(tiny_pt2, runner, tmp_path):
    """export/lgd_runner on the compiled package (its scripted frontend, then the text and query programs):
    the grasps lgdkit.load_model(...).predict gives on the same image, prompt and seed, printed as lgdkit
    prints them; and its timing mode times the cached prompt too."""
    from test_export_cpp import run_runner, write_pnm

    from lgdkit.detect import Detection
    from lgdkit.imageio import read_image

    out, _ = tiny_pt2
    pkg = load_model(str(out))
    rng = np.random.default_rng(3)
    for shape, prompt, seed in [((50, 80, 3), "grasp the green mug", 5), ((121, 40, 3), "pick up the red block", 0)]:
        img = write_pnm(tmp_path / f"{shape[0]}.ppm", rng.integers(0, 256, shape))
        res = run_runner(runner, out, img, prompt, "--seed", seed)
        assert res.returncode == 0, res.stderr
        got = json.loads(res.stdout)
        want = Detection(str(img), prompt, str(out), pkg.predict(read_image(img), prompt, seed=seed).grasps).to_json()
        assert got["grasps"] == want["grasps"]
        assert json.dumps(want["grasps"], separators=(", ", ": ")) in res.stdout
    timed = json.loads(run_runner(runner, out, img, prompt, "--runs", 2, "--warmup", 0).stdout)
    assert set(timed["latency_ms"]) >= {"prompt_each_call", "cached_prompt"} and timed["latency_ms"]["threads"] == 2
    from lgdkit.bench import bench_exports  # and `lgdkit bench latency --model X.pt2` times the runner on it

    row = bench_exports([str(out)], runs=2, warmup=0, show_progress=False, runner=runner)["exports"][0]
    assert row["cpp_runner"]["cached prompt"]["p50_ms"] > 0
