"""Mesh asset libraries (lgdkit.scene.assets, asset_import): import, checks, scenes with real objects."""

import json
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from lgdkit.errors import DataFormatError, InputError
from lgdkit.scene.assets import AssetLibrary, object_parts, scene_categories

# A 2-material box: a white body (y up, 10 tall) with a red top face, in Sweet Home 3D's y-up convention.
BOX_OBJ = """mtllib box.mtl
v -1 0 -1
v 1 0 -1
v 1 10 -1
v -1 10 -1
v -1 0 1
v 1 0 1
v 1 10 1
v -1 10 1
usemtl white
f 1 2 3 4
f 5 6 7 8
f 1 2 6 5
f 2 3 7 6
f 4 1 5 8
usemtl red
f 3 4 8 7
"""
BOX_MTL = "newmtl white\nKd 0.9 0.9 0.9\nnewmtl red\nKd 0.9 0.05 0.05\n"
PROPS = """id=test
id#1=Test#mug
name#1=Coffee mug
model#1=/test/mug/box.obj
width#1=8
depth#1=12
height#1=10
creator#1=Someone
id#2=Test#stapler
name#2=Stapler
model#2=/test/stapler/box.obj
width#2=3
depth#2=12
height#2=4
id#3=Test#sofa
name#3=Sofa
model#3=/test/sofa/box.obj
width#3=200
depth#3=90
height#3=80
id#4=Test#teddy
name#4=Teddy bear
model#4=/blendswap-cc-0/teddyBear/teddyBear.obj
width#4=33.1
depth#4=21.8
height#4=32.2
id#5=Test#bowl
name#5=Bowl
model#5=/scopia/bowl/bowl.obj
width#5=40
depth#5=40
height#5=20
id#6=Test#ruler
name#6=Ruler
model#6=/blendswap-cc-0/ruler/ruler.obj
width#6=31.2
depth#6=3.4
height#6=0.17
id#7=Test#cctv
name#7=CCTV
model#7=/scopia/CCTV/CCTV.obj
width#7=14
depth#7=14
height#7=11.7
id#8=Test#book
name#8=Book
model#8=/blendswap-cc-by/book/book.obj
width#8=28.1
depth#8=18.4
height#8=2.4
"""
# Version-2 items of the fixture catalogue (their real catalogue model paths) and their folders in the zip.
V2_MODELS = ("blendswap-cc-0/teddyBear/teddyBear.obj", "scopia/bowl/bowl.obj", "blendswap-cc-0/ruler/ruler.obj")
# Version-3 items of the fixture catalogue (the book's name is version 1's, its 28 cm catalogue size is not).
V3_MODELS = ("scopia/CCTV/CCTV.obj", "blendswap-cc-by/book/book.obj")
CUBE = "\n".join(f"v {x} {y} {z}" for x in (-.03, .03) for y in (-.02, .02) for z in (0, .05)) + """
f 1 2 4 3
f 5 7 8 6
f 1 5 6 2
f 3 4 8 7
f 1 3 7 5
f 2 6 8 4
"""


def _sources(tmp: Path) -> tuple[Path, Path]:
    sh3d = tmp / "sh3d"
    sh3d.mkdir()
    wood = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (160, 160, 3), dtype=np.uint8))[1]
    with zipfile.ZipFile(sh3d / "Test-CC-0.sh3f", "w") as z:
        z.writestr("PluginFurnitureCatalog.properties", PROPS)
        z.writestr("LICENSE.TXT", "This file is under the Creative Commons Zero (Public Domain) license")
        for item in ("mug", "stapler", "sofa"):
            z.writestr(f"test/{item}/box.obj", BOX_OBJ)
            z.writestr(f"test/{item}/box.mtl", BOX_MTL)
        for model in V2_MODELS + V3_MODELS:
            z.writestr(model, BOX_OBJ.replace("box.mtl", "m.mtl"))
            z.writestr(model.rsplit("/", 1)[0] + "/m.mtl", BOX_MTL)
        z.writestr("test/mug/oak_wood.jpg", wood.tobytes())
    ycb = tmp / "ycb"
    banana = ycb / "YcbBanana"
    banana.mkdir(parents=True)
    tex = np.zeros((64, 64, 3), np.uint8)
    tex[:] = (30, 200, 230)  # BGR yellow
    cv2.imwrite(str(banana / "texture_map.png"), tex)
    (banana / "textured.mtl").write_text("newmtl m\nKd 1 1 1\nmap_Kd texture_map.png\n")
    uv_cube = CUBE.replace("f 1 2 4 3", "vt 0 0\nvt 1 0\nvt 1 1\nf 1/1 2/2 4/3")
    (banana / "textured.obj").write_text("mtllib textured.mtl\nusemtl m\n" + "\n".join(
        ln if not ln.startswith("f ") or "/" in ln else "f " + " ".join(f"{i}/1" for i in ln.split()[1:])
        for ln in uv_cube.splitlines()) + "\n")
    (banana / "collision_vhacd.obj").write_text(CUBE)
    pear = ycb / "YcbPear"  # visual mesh absent from the snapshot: the collision parts stand in
    pear.mkdir()
    (pear / "collision_vhacd.obj").write_text(CUBE)
    return sh3d, ycb


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> Path:
    from lgdkit.scene.asset_import import build_library

    tmp = tmp_path_factory.mktemp("assets")
    sh3d, ycb = _sources(tmp)
    summary = build_library(tmp / "lib", sweethome3d=sh3d, ycb=ycb, progress=False)
    assert summary["assets"] == 4  # the 2 m sofa is too large to grasp
    return tmp / "lib"


def test_import_normalises_units_up_axis_and_size(library):
    lib = AssetLibrary(library)
    mug = next(a for a in lib.assets if a.category == "mug")
    # catalogue width (x) 8 cm, depth (y) 12 cm, height (z) 10 cm: the model's y-up height becomes z
    assert np.allclose(mug.size_m, (0.08, 0.12, 0.10), atol=1e-3)
    v = np.array([[float(x) for x in ln.split()[1:]] for ln in mug.visual.read_text().splitlines()
                  if ln.startswith("v ")])
    assert np.allclose((v.min(0) + v.max(0)) / 2, 0, atol=1e-6), "not centred on its bounding box"
    # the red material is the top face (max z), the white the rest: two atlas cells, colour of the larger
    atlas = cv2.imread(str(mug.texture))[:, :, ::-1].reshape(-1, 3)
    assert len({tuple(c) for c in atlas if c.any()}) == 2
    assert mug.color == "white"
    assert mug.split == "base" and mug.noun == "mug"  # the procedural library's own split and noun
    stapler = lib.categories["stapler"]
    assert stapler.split == "new" and stapler.parts == ("body",)
    banana = next(a for a in lib.assets if a.category == "banana")
    assert banana.color == "yellow", "a single textured material keeps its texture's colour"
    assert {a.category for a in lib.assets} == {"mug", "stapler", "banana", "pear"}
    assert lib.surfaces, "the oak texture should become a table surface"
    prov = json.loads((library / "surfaces.json").read_text())
    assert all((library / p["licence_file"]).is_file() for p in prov.values())
    assert all(a.licence and (library / "LICENSES").is_dir() for a in lib.assets)


def test_library_errors_are_one_line(library, tmp_path):
    with pytest.raises(InputError, match="not an asset library"):
        AssetLibrary(tmp_path)
    with pytest.raises(InputError, match=r"a file, not an asset library folder \(give its folder"):
        AssetLibrary(library / "assets.json")  # the index itself, not its folder
    broken = tmp_path / "broken"
    import shutil

    shutil.copytree(library, broken)
    doc = json.loads((broken / "assets.json").read_text())
    (broken / "meshes" / doc["assets"][0]["id"] / "collision.obj").unlink()
    with pytest.raises(DataFormatError, match="is incomplete"):
        AssetLibrary(broken)
    for field, value, msg in (("split", "new", "procedural library has it"), ("color", "mauve", "colour"),
                              ("size_m", [0, 1, 1], "size_m"), ("id", "../x", "plain folder name")):
        d = json.loads((library / "assets.json").read_text())
        mug = next(a for a in d["assets"] if a["category"] == "mug")
        mug[field] = value
        bad = tmp_path / f"bad_{field}"
        shutil.copytree(library, bad)
        (bad / "assets.json").write_text(json.dumps(d))
        with pytest.raises(DataFormatError, match=msg):
            AssetLibrary(bad)


def test_build_refuses_without_sources_or_onto_a_foreign_folder(tmp_path):
    from lgdkit.scene.asset_import import build_library

    with pytest.raises(InputError, match="at least one source"):
        build_library(tmp_path / "x")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="not an asset library"):
        build_library(tmp_path / "foreign", ycb=tmp_path)


def test_scenes_with_assets_build_render_and_prompt(library, tmp_path):
    from lgdkit.data.native import NativeDataset
    from lgdkit.data.synthetic import generate_dataset
    from lgdkit.scene import SceneSpec
    from lgdkit.scene.prompts import resolve_reference

    out = tmp_path / "ds"
    s = generate_dataset(out, 6, seed=1, progress=False, assets=str(library), asset_prob=1.0, max_tilt_deg=40)
    assert s["scenes_written"] == 6
    ds = NativeDataset(out)
    ds.validate()
    info = json.loads((out / "info.json").read_text())
    assert info["config"]["assets"] == str(library) and len(info["assets_sha256"]) == 64
    assert "stapler" in info["category_split"]["new"]
    lib = AssetLibrary(library)
    cats = scene_categories(lib)
    n_asset = 0
    for rec in ds.scenes.values():
        spec = SceneSpec.from_dict(rec["spec"])
        for o in spec.objects:
            if o.asset:
                n_asset += 1
                assert o.color == lib.by_id[o.asset].color and object_parts(o, cats) == ("body",)
    assert n_asset > 0
    asset_targets = 0
    for i in range(len(ds)):
        sample = ds[i]
        spec = SceneSpec.from_dict(ds.scenes[sample.scene_id]["spec"])
        assert resolve_reference(sample.prompt, spec, sample.target.category) == [sample.target.object_id]
        if spec.object(sample.target.object_id).asset:
            asset_targets += 1
            assert sample.target.part == "body"
            mask = ds.target_mask(sample)
            ix, iy = np.floor(sample.grasps[:, :2]).astype(int).T
            assert mask[iy, ix].all()
    assert asset_targets > 0
    # the same seed and settings give the same dataset
    again = tmp_path / "again"
    generate_dataset(again, 6, seed=1, progress=False, assets=str(library), asset_prob=1.0, max_tilt_deg=40)
    assert (out / "manifest.jsonl").read_bytes() == (again / "manifest.jsonl").read_bytes()


def test_generate_checks_asset_settings(library, tmp_path):
    from lgdkit.data.synthetic import generate_dataset

    with pytest.raises(InputError, match="asset_prob"):
        generate_dataset(tmp_path / "a", 1, progress=False, assets=str(library), asset_prob=1.5)
    with pytest.raises(InputError, match="max_tilt_deg"):
        generate_dataset(tmp_path / "b", 1, progress=False, max_tilt_deg=80)
    with pytest.raises(InputError, match="not an asset library"):
        generate_dataset(tmp_path / "c", 1, progress=False, assets=str(tmp_path))
    for bad in ((0.5, 0.3), (0.05, 0.4), (0.3,)):
        with pytest.raises(InputError, match="camera_dist_m"):
            generate_dataset(tmp_path / "d", 1, progress=False, camera_dist_m=bad)


def test_camera_distance_range_is_respected():
    from lgdkit.scene.camera import sample_camera

    for seed in range(20):
        cam = sample_camera(np.random.default_rng(seed), 224, "randomized", dist_m=(0.3, 0.32), max_tilt_deg=45)
        eye = cam.T_world_camera[:3, 3]
        assert 0.3 - 0.05 <= np.linalg.norm(eye) <= 0.32 + 0.05  # the target jitters by at most 3 cm
        tilt = np.degrees(np.arccos(-cam.T_world_camera[2, 2]))
        assert tilt <= 45.0 + 1e-6


def test_cli_assets_check_and_build_errors(library, capsys):
    from lgdkit.cli import main

    assert main(["data", "assets", "check", str(library)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["assets"] == 4 and out["categories_per_split"]["new"] == 1
    assert main(["data", "assets", "build", "/nonexistent/out"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "at least one source" in err[0]


def test_sim_grasp_loop_sees_asset_objects(library):
    from lgdkit.grasping import parse_prompt, run_trials

    cats = scene_categories(AssetLibrary(library))
    assert parse_prompt("grasp the stapler", cats).category == "stapler"
    with pytest.raises(InputError, match="names no object"):
        parse_prompt("grasp the stapler")  # the procedural library has no stapler
    res = run_trials("grasp the stapler", scene="single", seed=0, trials=1, detector="oracle",
                     assets=str(library))
    assert len(res) == 1 and res[0].target.endswith("stapler")
    from lgdkit.grasping.sim_trials import bench_sim

    r = bench_sim(trials=1, detectors=("oracle",), scenes=("single",), assets=str(library))
    assert r["assets"] == str(library) and r["assets_version"] == 1  # a version-1 index names no version
    assert bench_sim(trials=1, detectors=("oracle",), scenes=("single",))["assets_version"] is None


def _v2_sources(tmp: Path) -> tuple[Path, Path]:
    """Small stand-ins for pybullet_data (a domino, a mug with its own collision mesh) and an unpacked
    robosuite wheel (a textured lemon and the wheel's licence file)."""
    pb = tmp / "pybullet_data"
    (pb / "domino").mkdir(parents=True)
    (pb / "domino" / "domino.obj").write_text(CUBE)
    (pb / "objects").mkdir()
    (pb / "objects" / "mug.obj").write_text(CUBE)
    (pb / "objects" / "mug_col.obj").write_text(CUBE)
    rs = tmp / "robosuite_wheel"
    objs = rs / "robosuite" / "models" / "assets" / "objects" / "meshes"
    objs.mkdir(parents=True)
    tex_dir = rs / "robosuite" / "models" / "assets" / "textures"
    tex_dir.mkdir()
    tex = np.zeros((32, 32, 3), np.uint8)
    tex[:] = (30, 200, 230)  # BGR yellow
    cv2.imwrite(str(tex_dir / "lemon.png"), tex)
    (objs / "lemon.mtl").write_text("newmtl m\nKd 1 1 1\nmap_Kd ../../textures/lemon.png\n")
    (objs / "lemon.obj").write_text("mtllib lemon.mtl\nusemtl m\nvt 0 0\n" + "\n".join(
        "f " + " ".join(f"{i}/1" for i in ln.split()[1:]) if ln.startswith("f ") else ln
        for ln in CUBE.splitlines()) + "\n")
    lic = rs / "robosuite-1.5.2.dist-info" / "licenses"
    lic.mkdir(parents=True)
    (lic / "LICENSE").write_text("MIT License\n\nCopyright (c) 2022 Stanford Vision and Learning Lab\n")
    return pb, rs


@pytest.fixture(scope="module")
def library_v2(tmp_path_factory, library) -> Path:
    from lgdkit.scene.asset_import import build_library

    tmp = tmp_path_factory.mktemp("assets_v2")
    sh3d, ycb = _sources(tmp)
    pb, rs = _v2_sources(tmp)
    build_library(tmp / "lib", sweethome3d=sh3d, ycb=ycb, pybullet_data=pb, robosuite=rs, version=2,
                  reuse_collisions=library, progress=False)  # V-HACD runs on the version-2 items only
    return tmp / "lib"


def test_v2_imports_the_new_items_at_real_size_and_keeps_every_v1_record(library, library_v2):
    v1 = json.loads((library / "assets.json").read_text())
    v2 = json.loads((library_v2 / "assets.json").read_text())
    assert "version" not in v1 and v2["version"] == 2  # a version-1 index is what it was before versions
    by_id = {a["id"]: a for a in v2["assets"]}
    for rec in v1["assets"]:
        assert by_id[rec["id"]] == rec, f"version 2 changed the version-1 record {rec['id']}"
    new = {a["id"]: a for a in v2["assets"] if a["id"] not in {r["id"] for r in v1["assets"]}}
    by_cat = {a["category"]: a for a in new.values()}
    assert set(by_cat) == {"teddy_bear", "bowl", "ruler", "domino", "mug", "lemon"}
    # a 25 cm ruler whose catalogue model is a 1.7 mm sheet keeps the thinnest real thickness, 3 mm
    assert np.allclose(by_cat["ruler"]["size_m"], (0.25, 0.034 * 0.25 / 0.312, 0.003), atol=1e-3)
    teddy = by_cat["teddy_bear"]
    # the catalogue's 33.1 x 21.8 x 32.2 cm display model, scaled uniformly to a 25 cm teddy bear
    assert np.allclose(teddy["size_m"], np.array([33.1, 21.8, 32.2]) * 0.25 / 33.1, atol=1e-3)
    assert (teddy["split"], teddy["noun"]) == ("new", "teddy bear")  # the procedural library's own
    assert max(by_cat["bowl"]["size_m"]) == pytest.approx(0.16, abs=1e-3)
    assert by_cat["domino"]["source"] == "pybullet_data" and max(by_cat["domino"]["size_m"]) == pytest.approx(0.05)
    assert by_cat["mug"]["color"] == "red" and by_cat["mug"]["split"] == "base"
    lemon = by_cat["lemon"]
    assert (lemon["source"], lemon["licence"], lemon["color"]) == ("robosuite", "MIT", "yellow")
    assert lemon["mass_kg"] == 0.1 and max(lemon["size_m"]) == pytest.approx(0.07, abs=1e-3)


def test_every_asset_names_its_licence_file(library, library_v2):
    for lib in (library, library_v2):
        for a in json.loads((lib / "assets.json").read_text())["assets"]:
            text = (lib / a["licence_file"]).read_text()
            assert a["licence"] and text.strip(), a["id"]
    assert "MIT License" in (library_v2 / "LICENSES" / "robosuite.txt").read_text()
    assert "zlib" in (library_v2 / "LICENSES" / "pybullet_data.txt").read_text()


def test_check_accepts_both_library_versions(library, library_v2, capsys):
    from lgdkit.cli import main

    for lib, version in ((library, 1), (library_v2, 2)):
        assert main(["data", "assets", "check", str(lib)]) == 0
        assert json.loads(capsys.readouterr().out)["version"] == version
    d = json.loads((library_v2 / "assets.json").read_text())
    d["version"] = 7
    bad = library_v2.parent / "future"
    import shutil

    shutil.copytree(library_v2, bad)
    (bad / "assets.json").write_text(json.dumps(d))
    with pytest.raises(DataFormatError, match="library version 7"):
        AssetLibrary(bad)


def test_item_tables_map_each_source_item_once_and_by_version():
    from lgdkit.scene import asset_import as ai
    from lgdkit.scene.objects import CATEGORIES

    teddy = {"name": "Teddy bear", "model": "/blendswap-cc-0/teddyBear/teddyBear.obj",
             "width": "33.1", "depth": "21.8", "height": "32.2"}
    assert ai.sh3d_entry(teddy, 1) is None and ai.sh3d_entry(teddy, 2) == ("teddy_bear", "teddy bear", 0.25)
    big_cup = {"name": "Coffee cup", "model": "/x/cup.obj", "width": "40", "depth": "30", "height": "30"}
    assert ai.sh3d_entry(big_cup, 1) is None and ai.sh3d_entry(big_cup, 2) is None  # v1 size rule kept
    rows = [(c, n, s) for c, n, s in ai.SH3D_ITEMS_V2.values()]
    rows += [(c, n, s) for c, n, s, *_ in ai.PYBULLET_ITEMS.values()]
    rows += [(c, n, s) for c, n, s, _ in ai.ROBOSUITE_ITEMS.values()]
    nouns: dict[str, set] = {}
    for c, n, _ in [*rows, *((c, n, None) for c, n in ai.SH3D_ITEMS.values())]:
        nouns.setdefault(c, set()).add(CATEGORIES[c].noun if c in CATEGORIES else n)
    assert all(len(v) == 1 for v in nouns.values()), {c: v for c, v in nouns.items() if len(v) > 1}
    assert all(0.01 < s <= ai.MAX_SIZE_M for _, _, s in rows)
    assert not set(ai.SH3D_ITEMS_V2) & {m for m in ai.SH3D_ITEMS}  # keyed by model path, not by name


def test_split_rule_keeps_old_splits_is_deterministic_and_leaves_a_third_unseen():
    from lgdkit.scene import asset_import as ai
    from lgdkit.scene.objects import CATEGORIES

    for c in ai.V1_CATEGORIES:  # the rule version 1 had: the procedural split, else NEW_CATEGORIES
        old = CATEGORIES[c].split if c in CATEGORIES else ("new" if c in ai.NEW_CATEGORIES else "base")
        assert ai.category_split_of(c) == old, c
    v2 = ai.V1_CATEGORIES | {v[0] for t in (ai.SH3D_ITEMS_V2, ai.PYBULLET_ITEMS, ai.ROBOSUITE_ITEMS)
                             for v in t.values()}
    for cats in (ai.V1_CATEGORIES, v2):
        share = sum(ai.category_split_of(c) == "new" for c in cats) / len(cats)
        assert share >= 0.30, share
    # the hash rule sends about 35 % of unknown names to "new", each the same way every time
    names = [f"thing_{k}" for k in range(2000)]
    first = [ai.category_split_of(n) for n in names]
    assert first == [ai.category_split_of(n) for n in names]
    assert 0.31 < first.count("new") / len(names) < 0.39


def test_corrupt_or_missing_assets_and_sources_are_one_line(library, tmp_path, capsys):
    import shutil

    from lgdkit.cli import main
    from lgdkit.scene.asset_import import build_library

    bad = tmp_path / "bad"
    shutil.copytree(library, bad)
    aid = json.loads((bad / "assets.json").read_text())["assets"][0]["id"]
    visual = bad / "meshes" / aid / "visual.obj"
    visual.write_text("\n".join(ln for ln in visual.read_text().splitlines() if not ln.startswith("v ")))
    assert main(["data", "assets", "check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is corrupt" in err[0] and aid in err[0]
    (bad / "meshes" / aid / "texture.png").write_bytes(b"")
    with pytest.raises(DataFormatError, match="is empty"):
        AssetLibrary(bad)
    (tmp_path / "sh3d").mkdir()
    (tmp_path / "sh3d" / "Broken.sh3f").write_bytes(b"not a zip")
    with pytest.raises(DataFormatError, match="not a readable zip"):
        build_library(tmp_path / "out", sweethome3d=tmp_path / "sh3d", progress=False)
    with pytest.raises(InputError, match="library version 2"):
        build_library(tmp_path / "out", robosuite=tmp_path, progress=False)
    with pytest.raises(InputError, match="no robosuite objects folder"):
        build_library(tmp_path / "out", robosuite=tmp_path, version=2, progress=False)


def test_reuse_collisions_takes_the_convex_parts_of_an_identical_visual_mesh(library, tmp_path):
    import shutil

    from lgdkit.scene.asset_import import build_library

    old = tmp_path / "old"
    shutil.copytree(library, old)
    stapler = next(a for a in json.loads((old / "assets.json").read_text())["assets"] if a["category"] == "stapler")
    marked = CUBE.replace("v -0.03", "v -0.031")  # parts that V-HACD would not produce: only a copy has them
    (old / "meshes" / stapler["id"] / "collision.obj").write_text(marked)
    sh3d, ycb = _sources(tmp_path)
    build_library(tmp_path / "new", sweethome3d=sh3d, reuse_collisions=old, progress=False)
    assert (tmp_path / "new" / "meshes" / stapler["id"] / "collision.obj").read_text() == marked
    with pytest.raises(InputError, match="not an asset library"):
        build_library(tmp_path / "x", ycb=ycb, reuse_collisions=tmp_path, progress=False)


def test_an_item_of_impossible_size_is_refused_before_vhacd(tmp_path, monkeypatch):
    from lgdkit.scene import asset_import as ai

    _, rs = _v2_sources(tmp_path)
    monkeypatch.setitem(ai.ROBOSUITE_ITEMS, "lemon", ("lemon", "lemon", 0.001, 0.1))
    with pytest.raises(DataFormatError, match="robosuite item 'lemon' would be"):
        ai.build_library(tmp_path / "out", robosuite=rs, version=2, progress=False)


def test_a_malformed_obj_line_is_one_line_from_the_reader_and_from_check(library, tmp_path, capsys):
    import shutil

    from lgdkit.cli import main
    from lgdkit.scene.asset_import import ObjMesh

    obj = tmp_path / "m.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 x 0\nf 1 2 3\n")
    with pytest.raises(DataFormatError, match="malformed 'v' line 3"):
        ObjMesh(obj)
    bad = tmp_path / "bad"
    shutil.copytree(library, bad)
    aid = json.loads((bad / "assets.json").read_text())["assets"][0]["id"]
    collision = bad / "meshes" / aid / "collision.obj"
    collision.write_text(collision.read_text() + "f 1 two 3\n")
    assert main(["data", "assets", "check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is corrupt" in err[0] and aid in err[0] and "malformed 'f' line" in err[0]


def _stl_binary(v: np.ndarray) -> bytes:
    """A binary STL of the triangles v [T, 3, 3]."""
    rec = np.zeros(len(v), np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    rec["v"] = v
    return b"\0" * 80 + len(v).to_bytes(4, "little") + rec.tobytes()


def _cube_tris(lo, hi) -> np.ndarray:
    """The 12 triangles of an axis-aligned box."""
    c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return np.array([c[list(t)] for a, b, cc, d in quads for t in ((a, b, cc), (a, cc, d))])


def _v3_sources(tmp: Path) -> tuple[Path, Path]:
    """Small stand-ins for elpis-lab/YCB_Dataset (an apple: a textured box whose texture is black but for the
    red patch its UVs use, with two convex parts as binary and ASCII STL) and pybullet_data's duck (a mesh and
    a collision file of two separate parts)."""
    root = tmp / "YCB_Dataset"
    apple = root / "ycb" / "apple"
    apple.mkdir(parents=True)
    tex = np.zeros((64, 64, 3), np.uint8)
    tex[:16, :16] = (20, 20, 220)  # BGR red, top-left; the rest is a scan atlas's black background
    cv2.imwrite(str(apple / "texture_map.png"), tex)
    (apple / "textured.mtl").write_text("newmtl material_0\nKd 1 1 1\nmap_Kd texture_map.png\n")
    # every UV in the top-left patch (OBJ's v runs bottom-up)
    (apple / "textured.obj").write_text("mtllib textured.mtl\nusemtl material_0\nvt 0.05 0.95\nvt 0.2 0.95\n"
                                        "vt 0.1 0.8\n" + "\n".join(
        "f " + " ".join(f"{i}/{1 + k % 3}" for k, i in enumerate(ln.split()[1:])) if ln.startswith("f ") else ln
        for ln in CUBE.splitlines()) + "\n")
    (apple / "textured_coacd_0.stl").write_bytes(_stl_binary(_cube_tris((-.03, -.02, 0), (0, .02, .05))))
    tris = _cube_tris((0, -.02, 0), (.03, .02, .05))
    (apple / "textured_coacd_1.stl").write_text("solid p\n" + "".join(
        "facet normal 0 0 0\nouter loop\n" + "".join(f"vertex {x} {y} {z}\n" for x, y, z in t)
        + "endloop\nendfacet\n" for t in tris) + "endsolid p\n")
    pb = tmp / "pybullet_data"  # the version-2 stand-ins plus a duck
    pb.mkdir(exist_ok=True)
    (pb / "duck.obj").write_text(CUBE)
    far = CUBE.replace("v -0.03", "v 0.07").replace("v 0.03", "v 0.1")  # a second box, apart from the first
    shifted = "\n".join(f"f {' '.join(str(int(i) + 8) for i in ln.split()[1:])}" if ln.startswith("f ") else ln
                         for ln in far.splitlines())
    (pb / "duck_vhacd.obj").write_text(CUBE + shifted + "\n")
    return root, pb


@pytest.fixture(scope="module")
def library_v3(tmp_path_factory, library_v2) -> Path:
    from lgdkit.scene.asset_import import build_library

    tmp = tmp_path_factory.mktemp("assets_v3")
    sh3d, ycb = _sources(tmp)
    pb, rs = _v2_sources(tmp)
    ycb16k, pb = _v3_sources(tmp)
    build_library(tmp / "lib", sweethome3d=sh3d, ycb=ycb, pybullet_data=pb, robosuite=rs, ycb16k=ycb16k,
                  version=3, reuse_collisions=library_v2, progress=False)
    return tmp / "lib"


def test_v3_keeps_every_v2_record_and_file_and_every_old_category_split(library_v2, library_v3):
    from lgdkit.scene import asset_import as ai

    v2 = json.loads((library_v2 / "assets.json").read_text())
    v3 = json.loads((library_v3 / "assets.json").read_text())
    assert v3["version"] == 3
    by_id = {a["id"]: a for a in v3["assets"]}
    for rec in v2["assets"]:
        assert by_id[rec["id"]] == rec, f"version 3 changed the version-2 record {rec['id']}"
        for f in ("visual.obj", "collision.obj", "texture.png"):
            old, new = (lib / "meshes" / rec["id"] / f for lib in (library_v2, library_v3))
            assert old.read_bytes() == new.read_bytes(), (rec["id"], f)
    old_split = {a["category"]: a["split"] for a in v2["assets"]}
    for a in v3["assets"]:  # an old category keeps its split, whatever version 3 adds to it
        assert a["split"] == old_split.get(a["category"], ai.category_split_of(a["category"])), a["id"]
    new = {a["category"]: a for a in v3["assets"] if a["id"] not in {r["id"] for r in v2["assets"]}}
    assert set(new) == {"security_camera", "book", "apple", "duck"}
    # a name version 1 refused at its 28 cm catalogue size, taken by version 3 at a real 26 cm, real mass
    assert max(new["book"]["size_m"]) == pytest.approx(0.26, abs=1e-3) and new["book"]["mass_kg"] == 0.5
    apple = new["apple"]
    assert (apple["source"], apple["licence"], apple["mass_kg"]) == ("ycb16k", "CC-BY-4.0", 0.068)
    assert np.allclose(apple["size_m"], (0.06, 0.04, 0.05), atol=1e-4)  # metres as scanned, not rescaled
    assert (new["duck"]["split"], new["duck"]["noun"]) == ("base", "toy duck")  # the procedural library's


def test_v3_names_a_scan_by_the_texels_it_uses_not_its_black_atlas(library_v3):
    apple = next(a for a in json.loads((library_v3 / "assets.json").read_text())["assets"] if a["category"] == "apple")
    assert apple["color"] == "red"  # the whole image's mean is nearly black


def test_v3_collision_parts_stay_separate_convex_hulls(library_v3):
    import pybullet as pb

    for aid, parts in (("ycb16k_apple", 2), ("pybullet_duck", 2)):
        text = (library_v3 / "meshes" / aid / "collision.obj").read_text()
        assert text.count("o part_") == parts, aid
        client = pb.connect(pb.DIRECT)
        try:  # pybullet makes one convex hull per OBJ object: the gap between the parts stays free
            shape = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(library_v3 / "meshes" / aid / "collision.obj"),
                                            physicsClientId=client)
            body = pb.createMultiBody(0, shape, physicsClientId=client)
            assert len(pb.getCollisionShapeData(body, -1, physicsClientId=client)) == parts
        finally:
            pb.disconnect(client)
    duck = (library_v3 / "meshes" / "pybullet_duck" / "collision.obj").read_text()
    probe = pb.connect(pb.DIRECT)
    try:
        shape = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(library_v3 / "meshes" / "pybullet_duck" /
                                                                   "collision.obj"), physicsClientId=probe)
        pb.createMultiBody(0, shape, physicsClientId=probe)
        v = np.array([[float(x) for x in ln.split()[1:]] for ln in duck.splitlines() if ln.startswith("v ")])
        gap_x = float((v[:8, 0].max() + v[8:, 0].min()) / 2)  # between the two boxes
        hit = pb.rayTest([gap_x, 0.0, 1.0], [gap_x, 0.0, -1.0], physicsClientId=probe)[0][0]
        assert hit < 0  # one hull of both boxes would fill the gap
    finally:
        pb.disconnect(probe)


def test_v3_licences_check_and_item_tables(library_v3, capsys):
    from lgdkit.cli import main
    from lgdkit.scene import asset_import as ai
    from lgdkit.scene.objects import CATEGORIES

    for a in json.loads((library_v3 / "assets.json").read_text())["assets"]:
        assert a["licence"] and (library_v3 / a["licence_file"]).read_text().strip(), a["id"]
    text = (library_v3 / "LICENSES" / "ycb16k.txt").read_text()
    assert "CC BY 4.0" in text and "elpis-lab/YCB_Dataset" in text
    assert main(["data", "assets", "check", str(library_v3)]) == 0
    assert json.loads(capsys.readouterr().out)["version"] == 3
    rows = [(c, n) for c, n, *_ in ai.SH3D_ITEMS_V3.values()] + [(c, n) for c, n, *_ in ai.PYBULLET_ITEMS_V3.values()]
    rows += [(c, n) for c, n, _ in ai.YCB16K_ITEMS.values()]
    rows += [(c, n) for t in (ai.SH3D_ITEMS_V2, ai.PYBULLET_ITEMS, ai.ROBOSUITE_ITEMS) for c, n, *_ in t.values()]
    rows += list(ai.SH3D_ITEMS.values()) + [(c, n) for c, n, *_ in ai.YCB_ITEMS.values()]
    nouns: dict[str, set] = {}
    for c, n in rows:  # one noun per category across every version's tables
        nouns.setdefault(c, set()).add(CATEGORIES[c].noun if c in CATEGORIES else n)
    assert all(len(v) == 1 for v in nouns.values()), {c: v for c, v in nouns.items() if len(v) > 1}
    assert all(0.01 < s <= ai.MAX_SIZE_M and 0.001 <= m <= 20 for _, _, s, m in ai.SH3D_ITEMS_V3.values())
    assert not set(ai.SH3D_ITEMS_V3) & set(ai.SH3D_ITEMS_V2)
    assert all(0.001 <= m <= 20 for *_, m in ai.YCB16K_ITEMS.values())
    v3 = {c for c, _ in rows}
    assert sum(ai.category_split_of(c) == "new" for c in v3) / len(v3) >= 0.30


def test_v3_sources_missing_or_corrupt_are_one_line(tmp_path, capsys):
    from lgdkit.cli import main
    from lgdkit.scene.asset_import import build_library

    ycb16k, _ = _v3_sources(tmp_path)
    with pytest.raises(InputError, match="library version 3"):
        build_library(tmp_path / "out", ycb16k=ycb16k, version=2, progress=False)
    (tmp_path / "empty").mkdir()
    assert main(["data", "assets", "build", str(tmp_path / "out"), "--library-version", "3",
                 "--ycb16k", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds none of the YCB folders" in err[0]
    (ycb16k / "ycb" / "apple" / "textured_coacd_1.stl").write_text("not a mesh\n")
    with pytest.raises(DataFormatError, match="textured_coacd_1.stl is not an STL file"):
        build_library(tmp_path / "out", ycb16k=ycb16k, version=3, progress=False)
    assert not (tmp_path / "out").exists()


def _v4_sources(tmp: Path) -> Path:
    """Small stand-ins for ChenEating716/pybullet-URDF-models: a glue bottle with its texture image, a mug
    whose texture image the snapshot lacks (its MTL names it), both with a collision file of two parts, and a
    book holder scanned longer than ``MAX_SIZE_M``."""
    root = tmp / "pybullet-URDF-models" / "urdf_models" / "models"
    far = CUBE.replace("v -0.03", "v 0.07").replace("v 0.03", "v 0.1")
    shifted = "\n".join(f"f {' '.join(str(int(i) + 8) for i in ln.split()[1:])}" if ln.startswith("f ") else ln
                        for ln in far.splitlines())
    uv_cube = "vt 0.2 0.2\nvt 0.8 0.2\nvt 0.5 0.8\n" + "\n".join(
        "f " + " ".join(f"{i}/{1 + k % 3}" for k, i in enumerate(ln.split()[1:])) if ln.startswith("f ") else ln
        for ln in CUBE.splitlines()) + "\n"
    for name, tex in (("glue_1", True), ("mug", False)):
        d = root / name
        d.mkdir(parents=True)
        if tex:
            cv2.imwrite(str(d / "texture_map.jpg"), np.full((32, 32, 3), (200, 60, 30), np.uint8))  # BGR blue
        (d / "textured.obj.mtl").write_text("newmtl material_0\nKd 1 1 1\nmap_Kd texture_map.jpg\n")
        (d / "textured.obj").write_text("mtllib textured.obj.mtl\nusemtl material_0\n" + uv_cube)
        (d / "collision.obj").write_text(CUBE + shifted + "\n")
    d = root / "book_holder_2"
    d.mkdir()
    (d / "textured.obj").write_text("\n".join(f"v {x} {y} {z}" for x in (-.05, .05) for y in (-.12, .12)
                                              for z in (0, .32)) + CUBE[CUBE.index("\nf "):])
    (d / "collision.obj").write_text(CUBE)
    return root.parent.parent


def test_v4_imports_ocrtoc_scans_with_their_parts_licence_and_flat_colour_for_an_absent_texture(tmp_path, capsys):
    import pybullet as pb

    from lgdkit.cli import main
    from lgdkit.scene import asset_import as ai
    from lgdkit.scene.asset_import import build_library

    src = _v4_sources(tmp_path)
    with pytest.raises(InputError, match="library version 4"):
        build_library(tmp_path / "lib", ocrtoc=src, version=3, progress=False)
    build_library(tmp_path / "lib", ocrtoc=src, version=4, progress=False)
    lib = tmp_path / "lib"
    recs = {a["id"]: a for a in json.loads((lib / "assets.json").read_text())["assets"]}
    assert set(recs) == {"ocrtoc_glue_1", "ocrtoc_mug", "ocrtoc_book_holder_2"}
    glue, mug, holder = recs["ocrtoc_glue_1"], recs["ocrtoc_mug"], recs["ocrtoc_book_holder_2"]
    assert (glue["category"], glue["licence"], glue["color"]) == ("glue", "BSD", "blue")  # its own texture
    assert (mug["licence"], mug["author"], mug["mass_kg"]) == ("CC-BY-4.0", "OCRTOC (YCB)", 0.118)
    assert mug["color"] == "red"  # the table's colour: the MTL names a texture the snapshot lacks
    assert np.allclose(glue["size_m"], (0.06, 0.04, 0.05), atol=1e-4)  # metres as scanned
    assert max(holder["size_m"]) == pytest.approx(ai.MAX_SIZE_M, abs=1e-3)  # 32 cm scaled down
    assert "BSD" in (lib / glue["licence_file"]).read_text()
    client = pb.connect(pb.DIRECT)
    try:  # the source's two convex parts stay two hulls
        shape = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(lib / "meshes" / "ocrtoc_mug" / "collision.obj"),
                                        physicsClientId=client)
        body = pb.createMultiBody(0, shape, physicsClientId=client)
        assert len(pb.getCollisionShapeData(body, -1, physicsClientId=client)) == 2
    finally:
        pb.disconnect(client)
    assert main(["data", "assets", "check", str(lib)]) == 0
    assert json.loads(capsys.readouterr().out)["version"] == 4
    (tmp_path / "empty").mkdir()
    assert main(["data", "assets", "build", str(tmp_path / "out"), "--library-version", "4",
                 "--ocrtoc", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds none of the OCRTOC folders" in err[0]


def test_v5_gives_catalogue_items_without_a_mass_a_real_one_and_changes_nothing_else(library_v3, tmp_path):
    from lgdkit.scene import asset_import as ai

    sh3d, ycb = _sources(tmp_path)
    pb, rs = _v2_sources(tmp_path)
    ycb16k, pb = _v3_sources(tmp_path)
    ai.build_library(tmp_path / "lib", sweethome3d=sh3d, ycb=ycb, pybullet_data=pb, robosuite=rs, ycb16k=ycb16k,
                     version=5, reuse_collisions=library_v3, progress=False)
    v3 = {a["id"]: a for a in json.loads((library_v3 / "assets.json").read_text())["assets"]}
    doc = json.loads((tmp_path / "lib" / "assets.json").read_text())
    v5 = {a["id"]: a for a in doc["assets"]}
    assert doc["version"] == 5 and set(v5) == set(v3)
    remassed = set()
    for aid, old in v3.items():
        new = v5[aid]
        assert {k: v for k, v in new.items() if k != "mass_kg"} == {k: v for k, v in old.items() if k != "mass_kg"}
        box = round(max(0.02, min(1.5, ai.BOX_DENSITY * float(np.prod(old["size_m"])))), 3)
        if old["source"] == "sweethome3d" and old["mass_kg"] == box:  # no catalogue mass: its kind's
            assert new["mass_kg"] == ai.SH3D_MASS_KG[old["category"]], aid
            remassed.add(old["category"])
        else:  # a source's or a table's own mass stays
            assert new["mass_kg"] == old["mass_kg"], aid
    assert remassed == {"bowl", "mug", "ruler", "stapler", "teddy_bear"}
    assert v5["sh3d_test_cc_0_teddy_bear"]["mass_kg"] == 0.3 and v5["sh3d_test_cc_0_book"]["mass_kg"] == 0.5
    assert AssetLibrary(tmp_path / "lib").version == 5
    # every category a catalogue item without a mass can have is in the table
    cats = {c for c, _ in ai.SH3D_ITEMS.values()} | {c for c, *_ in ai.SH3D_ITEMS_V2.values()}
    assert cats <= set(ai.SH3D_MASS_KG)
    assert all(0.005 <= m <= 3.0 for m in ai.SH3D_MASS_KG.values())


def test_v4_item_table_keeps_one_noun_per_category_and_a_third_unseen():
    from lgdkit.scene import asset_import as ai
    from lgdkit.scene.objects import CATEGORIES

    rows = [(c, n) for c, n, *_ in ai.OCRTOC_ITEMS.values()] + [(c, n) for c, n, _ in ai.YCB16K_ITEMS.values()]
    rows += [(c, n) for t in (ai.SH3D_ITEMS_V2, ai.SH3D_ITEMS_V3, ai.PYBULLET_ITEMS, ai.PYBULLET_ITEMS_V3,
                              ai.ROBOSUITE_ITEMS) for c, n, *_ in t.values()]
    rows += list(ai.SH3D_ITEMS.values()) + [(c, n) for c, n, *_ in ai.YCB_ITEMS.values()]
    nouns: dict[str, set] = {}
    for c, n in rows:
        nouns.setdefault(c, set()).add(CATEGORIES[c].noun if c in CATEGORIES else n)
    assert all(len(v) == 1 for v in nouns.values()), {c: v for c, v in nouns.items() if len(v) > 1}
    assert ai.OCRTOC_YCB <= set(ai.OCRTOC_ITEMS)
    assert all(0.001 <= m <= 20 and all(0 <= x <= 1 for x in rgb) for *_, m, rgb in ai.OCRTOC_ITEMS.values())
    cats = {c for c, _ in rows}
    assert sum(ai.category_split_of(c) == "new" for c in cats) / len(cats) >= 0.30
