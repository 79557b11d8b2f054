"""The C++ runner (export/lgd_runner.cpp): built with cmake against the torch wheel's libtorch, it must print
the grasps Python gets from the same TorchScript artifact on the same image, in `lgdkit detect --json` form.

A scripted stand-in with the export's exact signature plays the artifact here:
``forward(image: Tensor[H, W, 3] uint8, prompt: str, seed: int = 0) -> Tensor[K, 6]``.
"""

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

import lgdkit
from lgdkit.detect import Detection
from lgdkit.imageio import read_image

torch = pytest.importorskip("torch")

pytestmark = pytest.mark.slow  # compiling against libtorch takes 20-40 s on two cores (conftest's runner)


class StandIn(torch.nn.Module):
    """Deterministic grasps from the image's size and mean colour, the prompt's length and the seed."""

    def forward(self, image: torch.Tensor, prompt: str, seed: int = 0) -> torch.Tensor:
        h = float(image.shape[0])
        w = float(image.shape[1])
        mean = image.to(torch.float32).mean(dim=(0, 1)) / 255.0
        k = torch.arange(5, dtype=torch.float32)
        n = float(len(prompt))
        x = w * (0.1 + 0.17 * k) + 7.0 * mean[0] + 0.013 * float(seed)
        y = h * (0.2 + 0.11 * k) + 3.0 * mean[1]
        gw = 10.0 + 0.37 * n + k
        gh = 5.0 + 2.0 * mean[2] + 0.0 * k
        theta = torch.remainder(0.3 * k + 0.01 * n + 0.001 * float(seed) + math.pi / 2, math.pi) - math.pi / 2
        score = (0.5 + mean.sum() / 6.0) / (1.0 + k)
        return torch.stack([x, y, gw, gh, theta, score], dim=1)


@pytest.fixture(scope="module")
def artifact(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("artifact") / "standin.ts"
    torch.jit.save(torch.jit.script(StandIn()), str(path), _extra_files={
        "config.json": json.dumps({"image_size": 224, "stand_in": True}),
        "lgdkit_version.txt": lgdkit.__version__,
    })
    return path


def write_pnm(path: Path, img: np.ndarray, maxval: int = 255) -> Path:
    """Binary PPM (P6, [H, W, 3]) or PGM (P5, [H, W]); 16-bit samples big-endian."""
    magic = b"P6" if img.ndim == 3 else b"P5"
    data = img.astype(">u2" if maxval > 255 else np.uint8).tobytes()
    path.write_bytes(magic + f"\n# lgdkit test\n{img.shape[1]} {img.shape[0]}\n{maxval}\n".encode() + data)
    return path


def python_json(artifact: Path, image_path: Path, prompt: str, seed: int, top_k: int | None) -> dict:
    """What lgdkit prints for the artifact, run from Python on the image as lgdkit reads it."""
    module = torch.jit.load(str(artifact))
    image = torch.from_numpy(read_image(image_path))
    grasps = module(image, prompt, seed).numpy()[:top_k]
    return Detection(str(image_path), prompt, str(artifact), grasps).to_json()


def run_runner(exe: Path, *args) -> subprocess.CompletedProcess:
    return subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("case", ["rgb8", "grey16", "rgb16-maxval1000"])
def test_runner_prints_what_python_gets(runner, artifact, tmp_path, case):
    rng = np.random.default_rng(5)
    if case == "rgb8":
        img = write_pnm(tmp_path / "scene.ppm", rng.integers(0, 256, (31, 45, 3)))
        prompt, seed, top_k = "grasp the mug by its handle", 3, None
    elif case == "grey16":
        img = write_pnm(tmp_path / "scene.pgm", rng.integers(0, 65536, (40, 27)), maxval=65535)
        prompt, seed, top_k = 'greif den Becher – am "Henkel"', 0, 2
    else:  # samples are taken as they are (no stretching to maxval), as OpenCV reads them
        img = write_pnm(tmp_path / "scene.ppm", rng.integers(0, 1001, (12, 16, 3)), maxval=1000)
        prompt, seed, top_k = "the 🍌, please", 11, None
    extra = [] if top_k is None else ["--top-k", top_k]
    res = run_runner(runner, artifact, img, prompt, "--seed", seed, "--threads", 1, *extra)
    assert res.returncode == 0, res.stderr
    (line,) = res.stdout.strip().splitlines()
    got = json.loads(line)
    want = python_json(artifact, img, prompt, seed, top_k)
    assert list(got) == ["source", "prompt", "model", "grasps", "timing_ms"]
    assert {k: got[k] for k in ("source", "prompt", "model")} == {k: want[k] for k in ("source", "prompt", "model")}
    assert len(got["grasps"]) == (5 if top_k is None else top_k)
    assert got["grasps"] == want["grasps"]  # the same float32 values
    # ... printed as lgdkit prints them (Python's json.dumps of the same objects).
    assert json.dumps(want["grasps"], separators=(", ", ": ")) in line
    assert json.dumps(want["prompt"]) in line
    assert set(got["timing_ms"]) == {"read", "load", "forward", "total"}
    if case != "rgb8":
        return
    # The seed reaches the model: another seed, other grasps.
    other = json.loads(run_runner(runner, artifact, img, prompt, "--seed", seed + 1, "--threads", 1).stdout)
    assert other["grasps"][0]["x"] != got["grasps"][0]["x"]


def test_runner_user_errors(runner, artifact, tmp_path):
    img = write_pnm(tmp_path / "a.ppm", np.full((8, 8, 3), 100))
    plain = tmp_path / "plain.ts"
    torch.jit.save(torch.jit.script(StandIn()), str(plain))  # no lgdkit extra files
    (tmp_path / "junk.ts").write_bytes(b"\x00not a zip archive" * 10)
    (tmp_path / "notes.ppm").write_text("hello")
    one = write_pnm(tmp_path / "one.ppm", np.zeros((1, 1, 3)))
    cases = [
        ((tmp_path / "missing.ts", img, "grasp it"), "model file not found"),
        ((plain, img, "grasp it"), "is not an lgdkit export"),
        ((tmp_path / "junk.ts", img, "grasp it"), "is not a TorchScript file"),
        ((artifact, tmp_path / "missing.ppm", "grasp it"), "image file not found"),
        ((artifact, tmp_path / "notes.ppm", "grasp it"), "PPM"),
        ((artifact, one, "grasp it"), "1x1"),
        ((artifact, img, "   "), "prompt is empty"),
        ((artifact, img, "x" * 10_000), "limit is 1000"),
        ((artifact, img), "usage"),
        ((artifact, img, "grasp it", "--seed", "abc"), "integer"),
    ]
    # Started together: each run mostly waits for the dynamic loader to map libtorch.
    procs = [subprocess.Popen([str(runner), *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for args, _ in cases]
    for (args, words), proc in zip(cases, procs, strict=True):
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (args, err)
        assert err.count("\n") == 1 and words in err, (args, err)
        assert out == ""


@pytest.fixture(scope="module")
def lgd_artifact(tmp_path_factory) -> Path:
    """A real (tiny, untrained) LGD export: tokenizer, MiniLM, backbone, fusion and sampler inside."""
    from lgdkit.export import export_model
    from lgdkit.model.config import make_config
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    out = tmp_path_factory.mktemp("lgd") / "lgd.ts"
    export_model(LGD(make_config("tiny")), out, steps=3, samples=4)
    return out


def test_runner_matches_python_on_a_real_lgd_export(runner, lgd_artifact, tmp_path):
    img = write_pnm(tmp_path / "scene.ppm", np.random.default_rng(2).integers(0, 256, (48, 80, 3)))
    res = run_runner(runner, lgd_artifact, img, "grasp the red mug by its handle", "--seed", 4, "--threads", 1)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout.strip().splitlines()[-1])
    want = python_json(lgd_artifact, img, "grasp the red mug by its handle", 4, None)
    assert len(got["grasps"]) == 4
    for g, w in zip(got["grasps"], want["grasps"]):
        assert g == pytest.approx(w, abs=1e-3)


def test_runner_reads_the_picture_lgdkit_export_suggests(runner, artifact, tmp_path):
    from lgdkit.export import runner_next_step

    hint = runner_next_step(tmp_path / "lgd.ts")
    res = run_runner(runner, artifact, tmp_path / "lgd_sample.ppm", "grasp the red block")
    assert res.returncode == 0, (hint, res.stderr)
    assert len(json.loads(res.stdout)["grasps"]) == 5


@pytest.mark.parametrize("precision", ["fp32", "bf16", "int8"])
def test_runner_times_a_frozen_export_at_each_precision_and_gives_pythons_grasps(runner, tmp_path, precision):
    """The frozen artifact (bf16 constants, int8 packed weights) loads in libtorch as in Python, and the timing
    mode reports p50 <= p95 for the prompt encoded each call and cached, after the one-shot line's grasps."""
    from lgdkit.export import export_model
    from lgdkit.model.config import make_config
    from lgdkit.model.lgd import LGD

    torch.manual_seed(1)
    ts = tmp_path / f"lgd_{precision}.ts"
    export_model(LGD(make_config("tiny")), ts, steps=2, samples=3, precision=precision)
    img = write_pnm(tmp_path / "scene.ppm", np.random.default_rng(3).integers(0, 256, (40, 56, 3)))
    res = run_runner(runner, ts, img, "grasp the red mug", "--threads", 1, "--runs", 3, "--warmup", 1)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout.strip().splitlines()[-1])
    want = python_json(ts, img, "grasp the red mug", 0, None)  # one thread (tests/conftest.py), as the runner
    for g, w in zip(got["grasps"], want["grasps"], strict=True):
        assert g == pytest.approx(w, abs=1e-3)
    lat = got["latency_ms"]
    assert (lat["runs"], lat["warmup"], lat["threads"]) == (3, 1, 1)
    for how in ("prompt_each_call", "cached_prompt"):
        assert 0 < lat[how]["p50"] <= lat[how]["p95"], how


def test_bench_latency_times_the_runner_beside_torchscript(runner, tmp_path):
    from lgdkit.bench import bench_latency
    from lgdkit.model.config import make_config
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    r = bench_latency(LGD(make_config("tiny")), runs=2, warmup=1, steps=2, samples=2, threads=1,
                      precisions=("fp32",), sweep_samples=(), sweep_threads=(1, 2), runner=runner,
                      show_progress=False)
    assert r["cpp_runner_note"] == str(runner)
    cells = {(v["precision"], v["samples"], v["threads"], v["prompt"]) for v in r["cpp_runner"]}
    assert cells == {("fp32", 2, t, how) for t in (1, 2) for how in ("prompt each call", "cached prompt")}
    assert all(0 < v["p50_ms"] <= v["p95_ms"] for v in r["cpp_runner"])


def _pt2_shaped(path: Path, files: dict, programs=("query", "text")) -> Path:
    """A zip laid out as torch's PT2 archives are (one root folder, ``.data/version``) with lgdkit's manifest
    (test_export_pt2.write_package's) plus ``files`` among its extra files, and placeholder programs."""
    import zipfile

    from test_export_pt2 import write_package

    tmp = write_package(path.with_suffix(".zip"), programs=programs, files=files)
    with zipfile.ZipFile(tmp) as src, zipfile.ZipFile(path, "w") as dst:
        for name in src.namelist():
            dst.writestr(name, src.read(name))
        dst.writestr("lgd/.data/version", "1\n")
    return path


def test_runner_refuses_a_broken_pt2_package_in_one_line(runner, tmp_path):
    from lgdkit.export_pt2 import FRONTEND_FILE, frontend_b64
    from lgdkit.model.text import WordPieceTokenizer

    img = write_pnm(tmp_path / "a.ppm", np.full((8, 8, 3), 100))
    tok = WordPieceTokenizer(["[PAD]", "[UNK]", "[CLS]", "[SEP]", "grasp", "it"], max_len=8)
    (tmp_path / "junk.pt2").write_bytes(b"\x00not a zip archive" * 10)
    cases = [
        (tmp_path / "junk.pt2", "is not a PT2 package"),
        (_pt2_shaped(tmp_path / "old.pt2", {}), "has no C++ frontend"),
        (_pt2_shaped(tmp_path / "bad.pt2", {FRONTEND_FILE: "QUJD"}), "C++ frontend (extra/frontend.ts.b64) does "
                                                                    "not load"),
        (_pt2_shaped(tmp_path / "stub.pt2", {FRONTEND_FILE: frontend_b64(tok, 64, 1)}),
         "its compiled programs do not load"),
    ]
    procs = [subprocess.Popen([str(runner), str(p), str(img), "grasp it"], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for p, _ in cases]
    for (path, words), proc in zip(cases, procs, strict=True):
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (path, err)
        assert err.count("\n") == 1 and words in err, (path, err)
        assert out == ""
