"""Augmented views of a dataset (lgdkit.data.augment, `lgdkit data augment`): images, segmentation, grasps
and the camera stay consistent; reruns continue and repeat; bad input is one line."""

import numpy as np
import pytest


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    from lgdkit.data.synthetic import generate_dataset

    root = tmp_path_factory.mktemp("aug") / "src"
    generate_dataset(root, 4, seed=3, size=96, progress=False)
    return root


def _seg_object(ds, scene_id):
    from lgdkit.data.native import decode_seg, read_seg

    return decode_seg(read_seg(ds.root / ds.scenes[scene_id]["seg"]))[0]


def test_views_keep_grasps_on_their_object_and_the_camera_true(source, tmp_path):
    from lgdkit.data.augment import augment_dataset
    from lgdkit.data.native import NativeDataset
    from lgdkit.geometry import transform_grasps
    from lgdkit.scene.camera import CameraSpec, project

    res = augment_dataset(source, tmp_path / "v", views=3, seed=1, show_progress=False)
    src, out = NativeDataset(source), NativeDataset(tmp_path / "v")
    assert out.validate()["samples"] == res["samples_total"] > 0
    turns = set()
    on_object = total = 0
    for i in range(len(out)):
        s = out[i]
        view = out.scenes[s.scene_id]["view"]
        turns.add(view["quarter_turns"])
        orig = src[src.index_of(s.id.rsplit("_a", 1)[0])]
        assert s.prompt == orig.prompt and s.target == orig.target and 0 < len(s.grasps) <= len(orig.grasps)
        # the grasp centres lie on the target object in the view's segmentation as in the source's
        seg = _seg_object(out, s.scene_id)
        H, W = seg.shape
        c = np.clip(s.grasps[:, :2].astype(int), 0, [W - 1, H - 1])
        on_object += int((seg[c[:, 1], c[:, 0]] == s.target.object_id).sum())
        total += len(c)
        # the view's camera projects every object where the view's map takes its source projection
        cam_src = CameraSpec.from_dict(src.scenes[view["of"]]["camera"])
        cam_view = CameraSpec.from_dict(out.scenes[s.scene_id]["camera"])
        pts = np.array([o["pose"][:3] for o in out.scenes[s.scene_id]["objects"]])
        uv = project(cam_src, pts)
        M = np.asarray(view["map"])
        assert np.allclose(project(cam_view, pts), uv @ M[:2, :2].T + M[:2, 2], atol=1e-6)
        # every grasp of the view is a source grasp through the same map
        mapped = transform_grasps(orig.grasps, M)
        gap = np.abs(s.grasps[:, None, :4] - mapped[None, :, :4]).max(-1).min(1)
        assert gap.max() < 1e-3
    assert on_object / total > 0.9
    assert len(turns) > 1  # the seeds turn the views differently


def test_rerun_continues_and_repeats(source, tmp_path):
    from lgdkit.data.augment import augment_dataset

    first = augment_dataset(source, tmp_path / "a", views=2, seed=5, show_progress=False)
    again = augment_dataset(source, tmp_path / "a", views=2, seed=5, show_progress=False)
    assert first["scenes_written"] > 0 and again["scenes_written"] == 0
    assert again["samples_total"] == first["samples_total"]
    other = augment_dataset(source, tmp_path / "b", views=2, seed=5, show_progress=False)
    names = sorted(p.name for p in (tmp_path / "a" / "images").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b" / "images").iterdir())
    assert all((tmp_path / "a" / "images" / n).read_bytes() == (tmp_path / "b" / "images" / n).read_bytes()
               for n in names)
    assert other["samples_total"] == first["samples_total"]


def test_bad_input_is_one_line(source, tmp_path, capsys):
    from lgdkit.cli import main

    assert main(["data", "augment", str(source), str(tmp_path / "o"), "--views", "0"]) != 0
    assert main(["data", "augment", str(tmp_path / "missing"), str(tmp_path / "o")]) != 0
    assert main(["data", "augment", str(source), str(source / "inside")]) != 0
    (tmp_path / "cornell").mkdir()
    (tmp_path / "cornell" / "pcd0100cpos.txt").write_text("1 1\n2 1\n2 2\n1 2\n")
    (tmp_path / "cornell" / "pcd0100r.png").write_bytes(b"")
    assert main(["data", "augment", str(tmp_path / "cornell"), str(tmp_path / "o")]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all("Traceback" not in line for line in err)
    assert "between 1 and 16" in err[0] and "does not exist" in err[1] and "outside" in err[2]
    assert "native" in err[3]
