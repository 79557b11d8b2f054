"""The data engine's renderers (``--renderer tiny|egl|mitsuba``): Mitsuba's re-render of a pybullet scene is
pixel-aligned with pybullet's segmentation, seeded, and optional; EGL keeps no texture of an earlier scene.

The Mitsuba tests need the lgdkit[render] extra (``make test-render``); without it they skip.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from lgdkit.bullet import new_client
from lgdkit.data.synthetic import SynthConfig, generate_dataset, make_scene
from lgdkit.errors import InputError, LgdkitError, NotAvailableError
from lgdkit.scene import build_scene, default_split, render, settle
from lgdkit.scene.builder import LightSpec, ObjectSpec, SceneSpec, TableSpec
from lgdkit.scene.camera import RENDERERS, CameraSpec, egl_client, intrinsics, look_at

SEED = 5


def _red_scene(client) -> tuple:
    """Four red objects of every geometry kind the builder makes (box, cylinder, sphere, a URDF mesh whose
    inertial frame is not its link frame) on a green table, seen obliquely by a 4:3 camera."""
    objects = [ObjectSpec(id=i, category=cat, color="red", scale=1.0, shape_seed=i, xy_m=xy, yaw_rad=yaw)
               for i, (cat, xy, yaw) in enumerate([("mug", (-0.07, -0.06), 0.4), ("ball", (0.07, -0.06), 0.0),
                                                   ("box", (-0.07, 0.07), 1.0), ("duck", (0.07, 0.07), 2.0)])]
    spec = SceneSpec(style="plain", objects=objects, table=TableSpec(rgb=(0.3, 0.5, 0.35)),
                     background_rgb=(0.2, 0.3, 0.25), light=LightSpec(direction=(0.3, -0.4, 1.0)))
    built = build_scene(client, spec)
    settle(client, built)
    camera = CameraSpec(intrinsics(160, 120, 50.0), look_at([0.22, -0.25, 0.32], [0.0, 0.0, 0.0], [0, 0, 1]),
                        160, 120)
    return built, camera


@pytest.fixture(scope="module")
def red_scene():
    client = new_client()
    built, camera = _red_scene(client)
    yield client, built, camera
    client.disconnect()


def test_without_mitsuba_the_renderer_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    from lgdkit.cli import main

    monkeypatch.setitem(sys.modules, "mitsuba", None)  # import mitsuba -> ImportError
    with pytest.raises(NotAvailableError, match=r"^--renderer mitsuba needs Mitsuba 3: pip install 'lgdkit\[render\]'"):
        generate_dataset(tmp_path / "d", 2, seed=SEED, size=64, progress=False, renderer="mitsuba")
    assert not (tmp_path / "d").exists()  # refused before anything is written
    assert main(["data", "generate", str(tmp_path / "d"), "--scenes", "1", "--renderer", "mitsuba"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["lgdkit data: error: --renderer mitsuba needs Mitsuba 3: pip install 'lgdkit[render]' "
                   "(or use --renderer tiny)."]
    with pytest.raises(InputError, match="Unknown renderer 'cycles'"):
        generate_dataset(tmp_path / "d", 2, seed=SEED, size=64, progress=False, renderer="cycles")


def test_the_cli_offers_every_renderer(capsys):
    from lgdkit.cli import main

    with pytest.raises(SystemExit):
        main(["data", "generate", "x", "--scenes", "1", "--renderer", "bogus"])
    assert f"choose from {', '.join(repr(r) for r in RENDERERS)}" in capsys.readouterr().err


def _red_mask(rgb: np.ndarray) -> np.ndarray:
    r, g, b = (rgb[..., k].astype(np.float32) for k in range(3))
    return (r > 25) & (r > 1.5 * g) & (r > 1.5 * b)


def test_mitsuba_silhouettes_match_pybullets_segmentation(red_scene):
    pytest.importorskip("mitsuba", reason="mitsuba is not installed (the lgdkit[render] extra): `make test-render`")
    from lgdkit.scene.pathtracer import render_rgb

    client, built, camera = red_scene
    _, _, seg = render(client, camera, built)
    rgb = render_rgb(client, camera, built, seed=1)
    assert rgb.shape == (120, 160, 3) and rgb.dtype == np.uint8
    red, objects = _red_mask(rgb), seg > 0
    iou = (red & objects).sum() / (red | objects).sum()
    assert iou > 0.9, iou
    for oid in built.body_of:  # every object is drawn where pybullet draws it
        mask = seg // 16 - 1 == oid
        assert mask.sum() > 100 and (red & mask).sum() / mask.sum() > 0.85, oid


def test_mitsuba_is_seeded_by_the_scene(red_scene):
    pytest.importorskip("mitsuba", reason="mitsuba is not installed (the lgdkit[render] extra): `make test-render`")
    from lgdkit.scene.pathtracer import render_rgb

    client, built, camera = red_scene
    a, b, c = (render_rgb(client, camera, built, seed=s) for s in (7, 7, 8))
    assert np.array_equal(a, b)
    assert np.abs(a.astype(int) - c).mean() > 1.0  # other lights and sampler noise


def test_mitsuba_loads_meshes_with_zero_normals(tmp_path, monkeypatch):
    """Degenerate faces of imported models carry zero normals; Mitsuba refuses such a mesh whole."""
    mi = pytest.importorskip("mitsuba", reason="mitsuba is not installed (the lgdkit[render] extra)")
    from lgdkit.scene.pathtracer import import_mitsuba, mesh_file

    import_mitsuba()
    monkeypatch.setenv("LGDKIT_CACHE", str(tmp_path / "cache"))
    obj = tmp_path / "tri.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 2 0\nvn 0 0 1\nvn 0 0 0\n"
                   "f 1//1 2//1 3//1\nf 1//2 2//2 1//2\n")
    with pytest.raises(RuntimeError, match="invalid vertex normal"):
        mi.load_dict({"type": "obj", "filename": str(obj)})
    fixed = mesh_file(str(obj))
    assert fixed != str(obj) and Path(fixed).is_relative_to(tmp_path / "cache")
    assert mi.load_dict({"type": "obj", "filename": fixed}).face_count() == 2
    good = tmp_path / "good.obj"
    good.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert mesh_file(str(good)) == str(good)


def _files(root: Path, sub: str) -> dict:
    return {p.name: p.read_bytes() for p in sorted((root / sub).iterdir())}


@pytest.mark.slow
def test_generate_with_mitsuba_keeps_labels_resumes_and_records_the_renderer(tmp_path):
    pytest.importorskip("mitsuba", reason="mitsuba is not installed (the lgdkit[render] extra): `make test-render`")
    kw = dict(seed=SEED, size=64, progress=False)
    generate_dataset(tmp_path / "tiny", 3, **kw)
    generate_dataset(tmp_path / "mi", 2, renderer="mitsuba", **kw)
    s = generate_dataset(tmp_path / "mi", 3, renderer="mitsuba", **kw)  # resumed: one more scene
    assert s["scenes_written"] == 1 and s["renderer"] == "mitsuba"
    generate_dataset(tmp_path / "mi_once", 3, renderer="mitsuba", workers=2, **kw)
    info = json.loads((tmp_path / "mi" / "info.json").read_text())
    assert info["config"]["renderer"] == "mitsuba" and info["renderer_version"].startswith("mitsuba 3.")
    # the same scenes, labels and masks; other pixels; the same pixels however the run was cut or spread
    for sub in ("seg", "depth"):
        assert _files(tmp_path / "mi", sub) == _files(tmp_path / "tiny", sub)
    assert (tmp_path / "mi" / "manifest.jsonl").read_bytes() == (tmp_path / "tiny" / "manifest.jsonl").read_bytes()
    assert _files(tmp_path / "mi", "images") == _files(tmp_path / "mi_once", "images")
    # path traced where the scene holds a sample; a scene without one keeps TinyRenderer's picture, and says so
    scenes = [json.loads(line) for line in (tmp_path / "mi" / "scenes.jsonl").read_text().splitlines()]
    labelled = {json.loads(line)["scene_id"] for line in (tmp_path / "mi" / "manifest.jsonl").read_text().splitlines()}
    mi, tiny = _files(tmp_path / "mi", "images"), _files(tmp_path / "tiny", "images")
    for sc in scenes:
        name = Path(sc["image"]).name
        assert (mi[name] != tiny[name]) == (sc["scene_id"] in labelled)
        assert sc.get("rgb_renderer") == (None if sc["scene_id"] in labelled else "tiny")
    assert labelled
    with pytest.raises(LgdkitError, match="renderer"):
        generate_dataset(tmp_path / "mi", 4, **kw)  # resuming with another renderer is refused


def test_without_the_egl_plugin_generate_says_so_before_writing(tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "eglRenderer" else real(name, *a))
    with pytest.raises(NotAvailableError, match="no EGL renderer plugin"):
        generate_dataset(tmp_path / "d", 1, seed=SEED, size=64, progress=False, renderer="egl")
    assert not (tmp_path / "d").exists()


def test_egl_draws_each_scene_with_its_own_textures():
    """The EGL plugin keeps a reset client's old textures under their ids: scene 1 must not depend on what was
    drawn before it."""
    cfg = SynthConfig(size=96, renderer="egl", category_split=default_split())
    try:
        egl_client().disconnect()
    except NotAvailableError as e:
        pytest.skip(str(e))
    client = new_client()
    try:
        alone = make_scene(client, SEED, 1, cfg)
        make_scene(client, SEED, 0, cfg)
        after = make_scene(client, SEED, 1, cfg)
        tiny = make_scene(client, SEED, 1, SynthConfig(**{**cfg.__dict__, "renderer": "tiny"}))
    finally:
        client.disconnect()
    assert np.array_equal(alone["rgb"], after["rgb"])
    assert not np.array_equal(alone["rgb"], tiny["rgb"])  # it is another renderer
    # the same scene: the two rasterisers disagree on edge pixels only
    assert (alone["seg"] == tiny["seg"]).mean() > 0.97


def test_only_scenes_that_hold_a_sample_are_path_traced(monkeypatch):
    """Labels need only TinyRenderer's segmentation and depth: a scene without samples skips the path tracer
    (nothing reads its picture) and records that its picture is TinyRenderer's."""
    import dataclasses

    import lgdkit.scene.pathtracer as pathtracer

    calls = []
    monkeypatch.setattr(pathtracer, "render_rgb", lambda *a, **k: calls.append(1) or np.zeros((64, 64, 3), np.uint8))
    cfg = SynthConfig(size=64, renderer="mitsuba", category_split=default_split(), min_grasps=10 ** 6)
    client = new_client()
    try:
        empty = make_scene(client, SEED, 0, cfg)
        assert not empty["samples"] and not calls and empty["scene"]["rgb_renderer"] == "tiny"
        full = make_scene(client, SEED, 0, dataclasses.replace(cfg, min_grasps=1))
    finally:
        client.disconnect()
    assert full["samples"] and calls == [1] and "rgb_renderer" not in full["scene"]
