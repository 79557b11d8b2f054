import json

import cv2
import pytest
from test_data_native import INFO, make_scene

from lgdkit.cli import main
from lgdkit.data.inspect import dataset_stats, format_stats, render_sample, show_sample, validate_dataset
from lgdkit.data.native import MANIFEST_FILE, NativeDataset, NativeWriter
from lgdkit.errors import DataFormatError, InputError


@pytest.fixture
def native(tmp_path):
    root = tmp_path / "ds"
    with NativeWriter(root, INFO) as w:
        for k in range(3):
            scene, rgb, depth, seg, samples, _ = make_scene(k)
            w.write_scene(scene, rgb, depth, seg, samples)
    return root


def test_show_sample_writes_png_with_caption(native, tmp_path):
    out = show_sample(native, id="s0001_00", out=tmp_path / "show" / "s.png")
    img = cv2.imread(str(out))
    # 48 x 64 is enlarged 7x (to >= 448 px) and the caption grows the canvas below it
    assert img.shape[1] == 64 * 7 and img.shape[0] > 48 * 7
    ds = NativeDataset(native)
    a = render_sample(ds, 2)
    # the mask tint and grasps change the picture: compare with the plain enlarged image
    plain = cv2.imread(str(ds[2].image))[..., ::-1].repeat(7, 0).repeat(7, 1)
    assert (a[: 48 * 7] != plain).any(axis=-1).sum() > 500
    with pytest.raises(InputError, match="out of range"):
        show_sample(ds, index=6, out=tmp_path / "x.png")
    with pytest.raises(InputError, match="no sample with id"):
        show_sample(ds, id="nope", out=tmp_path / "x.png")


def test_stats(native):
    st = dataset_stats(native)
    assert st["samples"] == 6 and st["scenes"] == 3 and st["format"] == "native"
    assert st["per_split"] == {"base": 3, "new": 3}
    assert st["per_category"] == {"mug": 3, "knife": 3}
    assert st["per_part"] == {"handle": 3, "(object)": 3}
    assert st["per_color"] == {"red": 3, "blue": 3}
    assert st["prompts_per_scene"] == {"mean": 2.0, "min": 2, "max": 2}
    assert st["grasps_per_sample"] == {"mean": 1.5, "min": 1, "max": 2} and st["grasps"] == 9
    assert st["mean_prompt_words"] == pytest.approx((7 + 4) / 2)
    assert st["heldout_template_samples"] == 3
    assert "6 samples in 3 scenes" in format_stats(st)


def test_cli_stats_show_validate(native, tmp_path, capsys):
    assert main(["data", "stats", str(native), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["samples"] == 6
    assert main(["data", "stats", str(native), "--format", "native"]) == 0
    assert "mug 3" in capsys.readouterr().out
    assert main(["data", "show", str(native), "--index", "1", "--out", str(tmp_path / "a.png")]) == 0
    assert (tmp_path / "a.png").is_file()
    assert main(["data", "validate", str(native)]) == 0
    assert "valid native dataset, 3 scenes, 6 samples" in capsys.readouterr().out
    lines = (native / MANIFEST_FILE).read_text().splitlines()
    lines[4] = lines[4].replace('"split":"base"', '"split":"seen"')
    (native / MANIFEST_FILE).write_text("\n".join(lines) + "\n")
    assert main(["data", "validate", str(native)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "manifest.jsonl line 5: 'split' must be 'base' or 'new'" in err
    with pytest.raises(DataFormatError, match="line 5"):
        validate_dataset(native)
    assert main(["data", "stats", str(native), "--format", "cornell"]) == 2
    assert "no Cornell grasp files" in capsys.readouterr().err


def test_cli_generate_passes_distractors_and_refuses_to_mix_settings(tmp_path, capsys):
    import json

    out = tmp_path / "g"
    args = ["data", "generate", str(out), "--scenes", "2", "--split", "base", "--style", "plain"]
    assert main(args + ["--distractors", "all"]) == 0
    assert json.loads((out / "info.json").read_text())["config"]["distractors"] == "all"
    capsys.readouterr()
    assert main(args[:4] + ["3"] + args[5:]) == 2  # the default, "split", would mix two datasets
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "different 'config'" in err


def test_stats_counts_a_scene_without_samples_as_validate_does(tmp_path, capsys):
    root = tmp_path / "ds"
    with NativeWriter(root, INFO) as w:
        for k in range(3):
            scene, rgb, depth, seg, samples, _ = make_scene(k)
            w.write_scene(scene, rgb, depth, seg, samples if k != 1 else [])  # nothing nameable in scene 1
    st = dataset_stats(root)
    assert st["scenes"] == validate_dataset(root)["scenes"] == 3  # stats said 2
    assert st["scenes_without_samples"] == 1 and st["samples"] == 4
    assert st["prompts_per_scene"]["min"] == 0
    assert main(["data", "stats", str(root)]) == 0
    assert "4 samples in 3 scenes (native format); 1 scene without a sample" in capsys.readouterr().out
