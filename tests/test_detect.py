"""`lgdkit detect` and its API, against a fake model with the real model's interface."""

import json
import math
import os
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lgdkit
from lgdkit import imageio
from lgdkit.cli import main
from lgdkit.detect import MAX_PROMPT_CHARS, Detection, detect, detect_batch, validate_prompt
from lgdkit.errors import InputError, ModelFileError
from lgdkit.imageio import VideoReader, VideoWriter


class FakeModel:
    """Finds the bright object by its moments; K noisy samples around it (plus one wrong, low-scored one).

    Same interface as lgdkit's model: ``predict(image, prompt, samples, steps, seed, top_k, prompt_cache)``
    -> ``.grasps [K, 6]`` sorted by score, ``.attention [H, W]``, ``.timing_ms``; ``encode_prompt``, which
    keeps encodings in ``prompt_cache`` as lgdkit's models do (``encoded`` lists the prompts really encoded).
    """

    name = "fake"

    def __init__(self, noise_px=3.0):
        from lgdkit.model.lgd import PromptCache

        self.noise_px = noise_px
        self.encoded, self.caches, self.shapes = [], [], []
        self.prompt_cache = PromptCache()

    def encode_prompt(self, prompt):
        return self.prompt_cache.get(prompt, lambda p: self.encoded.append(p) or ("emb", p))

    def predict(self, image, prompt, samples=None, steps=None, seed=0, top_k=None, prompt_cache=None):
        assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
        self.caches.append(prompt_cache)
        self.shapes.append(image.shape)
        h, w = image.shape[:2]
        k = samples or 8
        rng = np.random.default_rng(None if seed is None else seed + len(prompt) + int(image.sum()) % 997)
        mask = (image.max(axis=2) > 128).astype(np.uint8)
        m = cv2.moments(mask, binaryImage=True)
        if m["m00"] > 0:
            cx, cy = m["m10"] / m["m00"], m["m01"] / m["m00"]
        else:
            cx, cy = w / 2, h / 2
        g = np.zeros((k, 6), np.float32)
        g[:, 0] = cx + rng.normal(0, self.noise_px, k)
        g[:, 1] = cy + rng.normal(0, self.noise_px, k)
        g[:, 2], g[:, 3], g[:, 4] = 30, 12, 0.2
        g[:, 5] = np.sort(rng.uniform(0.6, 0.95, k))[::-1]
        g[-1] = [w - cx, h - cy, 20, 10, -1.0, 0.1]
        yy, xx = np.mgrid[0:h, 0:w]
        att = np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * (0.1 * max(h, w)) ** 2)).astype(np.float32)
        g = g[np.argsort(-g[:, 5])][:top_k]
        return SimpleNamespace(grasps=g, attention=att, timing_ms={"model": 1.5})


def scene(h=120, w=160, cx=100, cy=50):
    img = np.full((h, w, 3), 40, np.uint8)
    cv2.rectangle(img, (cx - 15, cy - 6), (cx + 15, cy + 6), (250, 220, 90), -1)
    return img


def save(path, rgb):
    assert cv2.imwrite(str(path), rgb[:, :, ::-1])
    return path


@pytest.fixture
def fake(monkeypatch):
    """lgdkit.load_model returns one FakeModel; ``fake.loads`` counts the loads."""
    model = FakeModel()
    model.loads = []

    def load_model(name_or_path="default", device="cpu", text_weights=None):
        model.loads.append((name_or_path, device))
        return model

    monkeypatch.setattr(lgdkit, "load_model", load_model)
    return model


def run_cli(capsys, *argv):
    rc = main(["detect", *map(str, argv)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_image_api_grasps_in_original_pixels(tmp_path):
    path = save(tmp_path / "a.png", scene(cx=100, cy=50))
    model = FakeModel(noise_px=0.5)
    (det,) = list(detect(path, "  grasp the yellow box ", model=model, top_k=4))
    assert isinstance(det, Detection) and det.prompt == "grasp the yellow box" and det.model == "fake"
    assert det.grasps.shape == (4, 6) and det.grasps.dtype == np.float32
    assert np.all(np.diff(det.grasps[:, 5]) <= 0)
    assert abs(det.grasps[0, 0] - 100) < 3 and abs(det.grasps[0, 1] - 50) < 3
    assert det.attention.shape == (120, 160)
    d = det.to_json()
    assert list(d) == ["source", "prompt", "model", "grasps", "timing_ms"]
    assert list(d["grasps"][0]) == ["x", "y", "w", "h", "theta", "score"]
    assert d["timing_ms"]["model"] == 1.5 and d["timing_ms"]["total"] >= d["timing_ms"]["read"]
    json.dumps(d)


def test_cli_json_and_table(tmp_path, capsys, fake):
    path = save(tmp_path / "a.png", scene())
    rc, out, err = run_cli(capsys, path, "grasp the box", "--json", "--top-k", "3", "--samples", "6")
    assert rc == 0, err
    (line,) = out.strip().splitlines()
    d = json.loads(line)
    assert d["source"] == str(path) and d["prompt"] == "grasp the box" and d["model"] == "default"
    assert len(d["grasps"]) == 3
    assert fake.loads == [("default", "cpu")]
    rc, out, _ = run_cli(capsys, path, "grasp the box")
    assert rc == 0
    lines = out.strip().splitlines()
    assert lines[0].startswith(str(path)) and '"grasp the box"' in lines[0]
    assert lines[1].split() == ["#", "x", "y", "w", "h", "theta", "score"]
    assert len(lines) == 2 + 8  # header, column names, the model's default number of samples
    first = lines[2].split()
    assert first[0] == "1" and abs(float(first[1]) - d["grasps"][0]["x"]) < 0.06


def test_any_image_the_user_has(tmp_path, capsys, fake):
    """Grey, RGBA, 16-bit and odd-sized images of several formats all reach the model as RGB uint8."""
    img = scene(97, 211, cx=60, cy=40)
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    cv2.imwrite(str(tmp_path / "grey.jpg"), grey)
    cv2.imwrite(str(tmp_path / "rgba.png"), np.dstack([img[:, :, ::-1], np.full(img.shape[:2], 255, np.uint8)]))
    cv2.imwrite(str(tmp_path / "deep.tiff"), img[:, :, ::-1].astype(np.uint16) * 257)
    save(tmp_path / "plain.bmp", img)
    rc, out, err = run_cli(capsys, tmp_path, "grasp the box", "--json", "--top-k", "1")
    assert rc == 0, err
    rows = [json.loads(s) for s in out.strip().splitlines()]
    assert [r["source"].rsplit("/", 1)[1] for r in rows] == ["deep.tiff", "grey.jpg", "plain.bmp", "rgba.png"]
    assert fake.shapes == [(97, 211, 3)] * 4
    for r in rows:
        assert abs(r["grasps"][0]["x"] - 60) < 12 and abs(r["grasps"][0]["y"] - 40) < 12
    # One model, one prompt encoding for the whole folder.
    assert len(fake.loads) == 1 and fake.encoded == ["grasp the box"]


def test_out_overlay_with_attention(tmp_path, capsys, fake):
    path = save(tmp_path / "a.png", scene())
    rc, _, err = run_cli(capsys, path, "grasp the box", "--out", tmp_path / "plain.png")
    assert rc == 0, err
    rc, _, err = run_cli(capsys, path, "grasp the box", "--out", tmp_path / "heat.png", "--attention")
    assert rc == 0, err
    plain, heat = imageio.read_image(tmp_path / "plain.png"), imageio.read_image(tmp_path / "heat.png")
    assert plain.shape[1] == 160 and plain.shape[0] >= 120  # the caption goes below the picture
    # The overlay differs from the input where the grasps are drawn, and the heat map tints the picture.
    assert np.abs(plain[:120].astype(int) - scene()).sum() > 0
    assert np.abs(heat[:120].astype(int) - plain[:120]).mean() > 5


def test_folder_out_writes_one_overlay_per_image(tmp_path, capsys, fake):
    src = tmp_path / "imgs"
    src.mkdir()
    save(src / "a.png", scene())
    save(src / "a.jpg", scene(cx=50))
    rc, out, err = run_cli(capsys, src, "grasp the box", "--json", "--out", tmp_path / "overlays")
    assert rc == 0, err
    assert sorted(p.name for p in (tmp_path / "overlays").iterdir()) == ["a_jpg.png", "a_png.png"]
    assert all(json.loads(s)["out"].endswith(".png") for s in out.strip().splitlines())


def write_moving_video(path, n=24, fps=12.0):
    truth = []
    with VideoWriter(path, fps) as vw:
        for i in range(n):
            cx, cy = 30 + 4 * i, 60 + 10 * math.sin(i / 4)
            truth.append((cx, cy))
            vw.write(scene(cx=int(round(cx)), cy=int(round(cy))))
    return truth


def test_video_stream_tracks_and_writes_annotated_video(tmp_path, capsys, fake):
    video = tmp_path / "clip.mp4"
    truth = write_moving_video(video)
    fake.noise_px = 4.0
    rc, out, err = run_cli(capsys, video, "grasp the box", "--json", "--out", tmp_path / "tracked.avi",
                           "--top-k", "2")
    assert rc == 0, err
    rows = [json.loads(s) for s in out.strip().splitlines()]
    assert [r["frame"] for r in rows] == list(range(24))
    assert all(len(r["grasps"]) == 2 and r["fps"] > 0 for r in rows)
    # The prompt is encoded once for the stream and its cache passed with every frame.
    assert fake.encoded == ["grasp the box"] and fake.caches == [("emb", "grasp the box")] * 24
    assert all(r["tracked"] is not None and r["track_status"] == "tracking" for r in rows[1:])
    tracked = np.array([[r["tracked"]["x"], r["tracked"]["y"]] for r in rows])
    raw = np.array([[r["grasps"][0]["x"], r["grasps"][0]["y"]] for r in rows])
    err_trk = np.linalg.norm(tracked - truth, axis=1)[4:].mean()
    err_raw = np.linalg.norm(raw - truth, axis=1)[4:].mean()
    assert err_trk < err_raw
    with VideoReader(tmp_path / "tracked.avi") as vr:
        frames = list(vr)
    assert len(frames) == 24 and frames[0].shape[1] == 160 and frames[0].shape[0] >= 120
    # Table mode prints one line per frame with the frame rate.
    rc, out, _ = run_cli(capsys, video, "grasp the box", "--max-frames", "5")
    lines = out.strip().splitlines()
    assert rc == 0 and len(lines) == 5 and lines[-1].startswith("frame     4") and "FPS" in lines[-1]


def test_camera_stream(tmp_path, capsys, fake, monkeypatch):
    video = tmp_path / "cam.avi"
    write_moving_video(video, n=8)
    monkeypatch.setattr(imageio, "_open_capture", lambda index: cv2.VideoCapture(str(video)))
    rc, out, err = run_cli(capsys, "--camera", 0, "grasp the box", "--json", "--max-frames", 6)
    assert rc == 0, err
    rows = [json.loads(s) for s in out.strip().splitlines()]
    assert len(rows) == 6 and rows[0]["source"] == "camera:0" and rows[-1]["tracked"] is not None


def test_batch(tmp_path, capsys, fake):
    data = tmp_path / "data"
    (data / "imgs").mkdir(parents=True)
    save(data / "imgs" / "a.png", scene(cx=100))
    save(data / "imgs" / "b.png", scene(cx=40))
    (data / "imgs" / "broken.png").write_bytes(b"\x89PNG not really")
    lines = [{"image": "imgs/a.png", "prompt": "grasp the box", "id": "q1"},
             {"image": str(data / "imgs" / "b.png"), "prompt": "grasp the box", "id": 7},
             {"image": "imgs/b.png", "prompt": "take the cup"},
             {"image": "imgs/broken.png", "prompt": "grasp the box", "id": "bad"}]
    pairs = data / "pairs.jsonl"
    pairs.write_text("\n".join(json.dumps(x) for x in lines) + "\n\n")
    rc, out, err = run_cli(capsys, "--batch", pairs, "--json", "--out", tmp_path / "ov")
    rows = [json.loads(s) for s in out.strip().splitlines()]
    assert rc == 2  # one query failed; the others still ran
    assert [r["id"] for r in rows] == ["q1", 7, 3, "bad"]
    assert abs(rows[0]["grasps"][0]["x"] - 100) < 12 and abs(rows[1]["grasps"][0]["x"] - 40) < 12
    assert "not an image" in rows[3]["error"] and "grasps" not in rows[3]
    assert len(fake.loads) == 1 and fake.encoded == ["grasp the box", "take the cup"]
    assert sorted(p.name for p in (tmp_path / "ov").iterdir()) == ["3.png", "7.png", "q1.png"]


def test_depth(tmp_path, capsys, fake):
    path = save(tmp_path / "a.png", scene())
    depth = np.full((120, 160), 0.8, np.float32)
    depth[:, 80:] = 0.55  # the box (x = 85..115) is nearer
    np.save(tmp_path / "d.npy", depth)
    rc, out, err = run_cli(capsys, path, "grasp the box", "--json", "--depth", tmp_path / "d.npy", "--top-k", "1")
    assert rc == 0, err
    assert json.loads(out)["grasps"][0]["depth_m"] == pytest.approx(0.55)
    np.save(tmp_path / "small.npy", depth[:60])
    rc, _, err = run_cli(capsys, path, "grasp the box", "--depth", tmp_path / "small.npy")
    assert rc == 2 and "must match" in err


def test_prompt_validation():
    assert validate_prompt(" pick the cup ") == "pick the cup"
    with pytest.raises(InputError, match="empty"):
        validate_prompt("   ")
    with pytest.raises(InputError, match=f"limit is {MAX_PROMPT_CHARS}"):
        validate_prompt("a" * (MAX_PROMPT_CHARS + 1))
    assert validate_prompt("a" * MAX_PROMPT_CHARS)


def bad_inputs(tmp_path):
    good = save(tmp_path / "good.png", scene())
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "notes.png").write_text("not an image")
    cv2.imwrite(str(tmp_path / "one.png"), np.zeros((1, 1, 3), np.uint8))
    (tmp_path / "nothing").mkdir()
    (tmp_path / "notes.mp4").write_text("not a video")
    tiff = cv2.imencode(".tiff", np.full((40, 40, 3), 7, np.uint8))[1].tobytes()
    (tmp_path / "cut.tiff").write_bytes(tiff[: len(tiff) // 2])
    (tmp_path / "bad.jsonl").write_text('{"image": "good.png", "prompt": "x"}\n{oops\n')
    os.mkfifo(tmp_path / "pipe.png")
    (tmp_path / "huge.png").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + (50000).to_bytes(4, "big") * 2
                                     + b"\x08\x02\x00\x00\x00" + b"\x00" * 40)
    (tmp_path / "dup.jsonl").write_text('{"image": "good.png", "prompt": "x", "id": "a/b"}\n'
                                        '{"image": "good.png", "prompt": "y", "id": "a_b"}\n')
    (tmp_path / "dup2.jsonl").write_text('{"image": "good.png", "prompt": "x"}\n'
                                         '{"image": "good.png", "prompt": "y", "id": 1}\n')
    (tmp_path / "deep.jsonl").write_text('{"image": "good.png", "prompt": "x", "id": ' + "[" * 100_000 + "]" * 100_000
                                         + "}\n")
    ansi = tmp_path / "\x1b[31mred\nline.png"
    return {
        "fifo": ([tmp_path / "pipe.png", "grasp it"], "not a regular file"),
        "50000x50000 header": ([tmp_path / "huge.png", "grasp it"], "50000x50000 pixels"),
        "control-only prompt": ([good, "\x01\x02\x7f"], "invisible characters only"),
        "zero-width prompt": ([good, "\u200b\u200d\ufeff \u2060"], "invisible characters only"),
        "duplicate overlay ids": (["--batch", tmp_path / "dup.jsonl"], "name the same overlay file"),
        "duplicate default id": (["--batch", tmp_path / "dup2.jsonl"], "id 1 is already used on line 1"),
        "deep batch json": (["--batch", tmp_path / "deep.jsonl"], "nests 100001 levels"),
        "ansi and newline in a name": ([ansi, "grasp it"], "red line.png"),
        "missing": ([tmp_path / "missing.png", "grasp it"], "not found"),
        "non-image": ([tmp_path / "notes.png", "grasp it"], "not an image"),
        "zero-size": ([tmp_path / "empty.png", "grasp it"], "empty"),
        "truncated tiff": ([tmp_path / "cut.tiff", "grasp it"], "not an image"),
        "1x1": ([tmp_path / "one.png", "grasp it"], "1x1"),
        "empty prompt": ([good, ""], "prompt is empty"),
        "10k prompt": ([good, "x" * 10_000], "limit is 1000"),
        "no prompt": ([good], "give a SOURCE and a PROMPT"),
        "empty folder": ([tmp_path / "nothing", "grasp it"], "holds no images"),
        "camera": (["--camera", 97, "grasp it"], "camera 97 does not open"),
        "out type": ([good, "grasp it", "--out", tmp_path / "o.mp4"], "picture path"),
        "attention without out": ([good, "grasp it", "--attention"], "give --out"),
        "bad batch line": (["--batch", tmp_path / "bad.jsonl"], "bad.jsonl:2: not valid JSON"),
        "not a video": ([tmp_path / "notes.mp4", "grasp it"], "not a video"),
        "top-k": ([good, "grasp it", "--top-k", 0], "--top-k must be at least 1"),
        "steps": ([good, "grasp it", "--steps", -2], "--steps must be at least 1"),
    }


def test_bad_input_is_one_line_exit_2_before_loading_the_model(tmp_path, capfd, fake):
    # capfd: what native code (OpenCV, FFmpeg) prints to the file descriptors counts too.
    for case, (argv, words) in bad_inputs(tmp_path).items():
        rc, out, err = run_cli(capfd, *argv)
        assert rc == 2, case
        assert err.count("\n") == 1 and words in err and "Traceback" not in err, (case, err)
        assert "\x1b" not in err, case
        assert out == ""
    assert fake.loads == []  # every input was checked before the model was loaded


def test_model_errors_propagate(tmp_path, capsys, monkeypatch):
    path = save(tmp_path / "a.png", scene())

    def broken(name_or_path="default", device="cpu", text_weights=None):
        raise ModelFileError(f"{name_or_path} is not an lgdkit checkpoint (no config.json).")

    monkeypatch.setattr(lgdkit, "load_model", broken)
    rc, _, err = run_cli(capsys, path, "grasp it", "--model", tmp_path / "junk")
    assert rc == 2 and "not an lgdkit checkpoint" in err and err.count("\n") == 1


def test_cuda_request_without_gpu(tmp_path, capsys, fake):
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA GPU; the no-GPU message cannot be shown")
    rc, _, err = run_cli(capsys, save(tmp_path / "a.png", scene()), "grasp it", "--device", "cuda")
    assert rc == 2 and "no CUDA GPU" in err


def test_api_batch_and_missing_image(tmp_path):
    (tmp_path / "p.jsonl").write_text(json.dumps({"image": "nope.png", "prompt": "grasp", "id": 1}) + "\n")
    with pytest.raises(InputError, match="p.jsonl:1: image not found"):
        detect_batch(tmp_path / "p.jsonl", model=FakeModel())


def test_with_the_real_model_class(tmp_path, capsys):
    """The same paths with lgdkit's own model (tiny preset, untrained): a checkpoint dir, then a stream."""
    from lgdkit.model.config import make_config
    from lgdkit.model.io import write_model_dir
    from lgdkit.model.lgd import LGD

    ckpt = write_model_dir(LGD(make_config("tiny")), tmp_path / "tiny")
    path = save(tmp_path / "a.png", scene(77, 131))
    rc, out, err = run_cli(capsys, path, "grasp the box", "--model", ckpt, "--json", "--top-k", "3",
                           "--samples", "4", "--steps", "2", "--out", tmp_path / "o.png", "--attention")
    assert rc == 0, err
    d = json.loads(out)
    assert d["model"] == str(ckpt) and len(d["grasps"]) == 3 and "prompt_encode" in d["timing_ms"]
    assert all(math.isfinite(v) for g in d["grasps"] for v in g.values())
    assert imageio.read_image(tmp_path / "o.png").shape[1] == 131
    video = tmp_path / "clip.avi"
    write_moving_video(video, n=3)
    model = lgdkit.load_model(str(ckpt))
    dets = list(detect(video, "grasp the box", model=model, samples=4, steps=2))
    assert [d.frame for d in dets] == [0, 1, 2] and all(d.tracked is not None for d in dets)
    assert dets[0].attention.shape == (120, 160)


def test_conf_keeps_confident_grasps_and_none_is_a_normal_answer(tmp_path, capsys, fake):
    path = save(tmp_path / "a.png", scene())
    rc, out, err = run_cli(capsys, path, "grasp the box", "--json", "--conf", "0.5")
    assert rc == 0, err
    d = json.loads(out)
    scores = [g["score"] for g in d["grasps"]]
    assert scores and min(scores) >= 0.5 and len(scores) == 7 and d["conf"] == 0.5  # the 0.1 outlier is gone
    rc, out, err = run_cli(capsys, path, "grasp the box", "--json", "--conf", "0.99")
    assert rc == 0 and err == ""
    assert json.loads(out)["grasps"] == []
    rc, out, _ = run_cli(capsys, path, "grasp the box", "--conf", "0.99")
    assert rc == 0 and "(no grasp scores 0.99 or more)" in out
    for bad in ("1.5", "-0.1", "nan"):
        rc, _, err = run_cli(capsys, path, "grasp the box", "--conf", bad)
        assert rc == 2 and "--conf is a minimum score between 0 and 1" in err


def test_conf_on_a_stream_and_a_batch(tmp_path, capsys, fake):
    video = tmp_path / "clip.mp4"
    write_moving_video(video, n=4)
    dets = list(detect(video, "grasp the box", model=fake, conf=0.99))
    assert len(dets) == 4 and all(len(d.grasps) == 0 and d.tracked is None for d in dets)
    (tmp_path / "q.jsonl").write_text(json.dumps({"image": str(save(tmp_path / "a.png", scene())),
                                                  "prompt": "grasp the box"}) + "\n")
    (det,) = detect_batch(tmp_path / "q.jsonl", model=fake, conf=0.5)
    assert len(det.grasps) == 7 and det.grasps[:, 5].min() >= 0.5


def test_read_time_of_a_single_image_counts_its_decoding(tmp_path, monkeypatch):
    path = save(tmp_path / "a.png", scene())
    real = imageio.read_image

    def slow_read(p, *a, **kw):
        import time

        time.sleep(0.05)
        return real(p, *a, **kw)

    monkeypatch.setattr(imageio, "read_image", slow_read)
    (det,) = detect(path, "grasp the box", model=FakeModel())
    assert det.timing_ms["read"] >= 50  # was ~0.01 ms: the image was decoded before the timer started
    assert det.timing_ms["total"] >= det.timing_ms["read"]


def test_a_stream_logs_no_line_per_frame(tmp_path, caplog, monkeypatch):
    import lgdkit.detect as det_mod

    video = tmp_path / "clip.mp4"
    write_moving_video(video, n=5)
    monkeypatch.setattr(det_mod, "FPS_LOG_EVERY_S", 0.0)  # a slow model: every frame past the interval
    with caplog.at_level("INFO", logger="lgdkit.detect"):
        assert len(list(detect(video, "grasp the box", model=FakeModel()))) == 5
    assert not [r for r in caplog.records if r.getMessage().startswith("frame ")]


def test_device_names(monkeypatch):
    import torch

    from lgdkit.device import resolve_device

    assert resolve_device("cpu") == "cpu"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == resolve_device(None) == "cpu"
    with pytest.raises(lgdkit.errors.NotAvailableError, match="no CUDA GPU"):
        resolve_device("cuda:0")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("auto") == resolve_device("cuda") == "cuda:0"
    assert resolve_device("CUDA:1") == "cuda:1"
    with pytest.raises(lgdkit.errors.NotAvailableError, match="cuda:0 to cuda:1"):
        resolve_device("cuda:2")
    with pytest.raises(InputError, match="auto, cpu, cuda or cuda:N"):
        resolve_device("gpu")


def test_cli_device_auto_is_the_default_and_is_resolved(tmp_path, capsys, fake):
    path = save(tmp_path / "a.png", scene())
    assert run_cli(capsys, path, "grasp it", "--json")[0] == 0
    assert run_cli(capsys, path, "grasp it", "--json", "--device", "cpu")[0] == 0
    assert fake.loads[0][1] == fake.loads[1][1] and fake.loads[0][1] in ("cpu", "cuda:0")
    rc, _, err = run_cli(capsys, path, "grasp it", "--device", "tpu")
    assert rc == 2 and "--device must be auto, cpu, cuda or cuda:N" in err


invisible = st.text(st.characters(whitelist_categories=["Cc", "Cf", "Zs", "Zl", "Zp", "Mn"]), max_size=20)


@settings(max_examples=300, deadline=None)
@given(invisible, st.text(st.characters(whitelist_categories=["L", "N", "P", "S"]), min_size=1, max_size=3))
def test_a_prompt_without_a_visible_character_is_refused(junk, word):
    with pytest.raises(InputError, match="empty|invisible"):
        validate_prompt(junk)
    assert word in validate_prompt(junk + word + junk)


def test_long_prompts_warn_and_invisible_ones_are_refused_by_the_model(caplog):
    import logging

    import torch

    from lgdkit.model.config import make_config
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    model = LGD(make_config("tiny")).eval()
    img = np.full((40, 50, 3), 90, np.uint8)
    window = model.cfg.text_max_len - 2
    with caplog.at_level(logging.WARNING, logger="lgdkit.model.lgd"):
        model.predict(img, "grasp the red mug by its handle", samples=2, steps=2)
        assert not caplog.records
        base = " ".join(["grasp the red mug"] * 10)  # 40 word pieces, more than the window
        a = model.predict(img, base + " then the cup", samples=2, steps=2).grasps
        b = model.predict(img, base + " then the knife", samples=2, steps=2).grasps
    assert np.array_equal(a, b)  # cut at the window: why the user has to be told
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 2 and f"window of {window} word pieces" in warned[0] and "then" not in warned[0]
    with pytest.raises(InputError, match="holds no word"):
        model.predict(img, "\u200b\u200c\u2060", samples=2, steps=2)


def test_grasp_centres_stay_inside_an_extreme_aspect_image():
    import torch

    from lgdkit.model.config import make_config
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    model = LGD(make_config("tiny")).eval()
    for h, w in ((20, 20000), (20000, 20), (3, 500)):
        img = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
        g = model.predict(img, "grasp the red mug", samples=8, steps=2, seed=1).grasps
        assert np.all((g[:, 0] >= 0) & (g[:, 0] <= w - 1) & (g[:, 1] >= 0) & (g[:, 1] <= h - 1)), (h, w, g[:, :2])
