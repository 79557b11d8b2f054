"""The object library, colours and scene building (lgdkit.scene.objects / colors / builder / camera)."""

import numpy as np
import pybullet as p
import pytest
from pybullet_utils.bullet_client import BulletClient

from lgdkit.scene import (
    CATEGORIES,
    COLOR_NAMES,
    COLORS,
    SceneSpec,
    build_scene,
    default_split,
    make_parts,
    nearest_color_name,
    project,
    render,
    sample_camera,
    sample_scene_spec,
    settle,
)
from lgdkit.scene.builder import LightSpec, LooksSpec, ObjectSpec, TableSpec, _sample_looks
from lgdkit.scene.camera import apply_looks, intrinsics


@pytest.fixture()
def client():
    c = BulletClient(p.DIRECT)
    yield c
    c.disconnect()


def test_library_has_twenty_categories_with_named_parts_and_a_70_30_split():
    assert len(CATEGORIES) >= 20
    multi = [c for c in CATEGORIES.values() if len(c.parts) > 1]
    assert len(multi) >= 15
    for c in CATEGORIES.values():
        assert c.grasp_part in c.parts and len(set(c.parts)) == len(c.parts) and len(c.parts) < 15
    split = default_split()
    assert set(split["base"]) | set(split["new"]) == set(CATEGORIES)
    assert not set(split["base"]) & set(split["new"])
    assert 0.65 <= len(split["base"]) / len(CATEGORIES) <= 0.75


@pytest.mark.parametrize("scale", [0.8, 1.2])
def test_primitive_geometry_is_deterministic_and_of_realistic_size(scale):
    for name, cat in CATEGORIES.items():
        if cat.mesh:
            continue
        parts = make_parts(name, 7, scale)
        assert [q.name for q in parts] == list(cat.parts)
        assert parts == make_parts(name, 7, scale)
        lo = np.min([pr.bounds()[0] for q in parts for pr in q.prims], axis=0)
        hi = np.max([pr.bounds()[1] for q in parts for pr in q.prims], axis=0)
        np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-9)  # re-centred on the bounding box
        size = hi - lo
        assert 0.02 <= size.max() <= 0.45, (name, size)


def test_colour_names_are_distinct_and_survive_randomised_lighting(client):
    """Each colour, rendered on a box under 8 random lights/looks, is classified back to its own name."""
    names = list(COLOR_NAMES)
    assert len(names) >= 10
    albedo = np.array([COLORS[n] for n in names])
    dist = np.linalg.norm(albedo[:, None] - albedo[None], axis=-1) + np.eye(len(names))
    assert dist.min() > 0.15
    rng = np.random.default_rng(0)
    objs = [ObjectSpec(id=k, category="box", color=n, scale=1.0, shape_seed=k,
                       xy_m=(-0.12 + 0.08 * (k % 4), -0.1 + 0.1 * (k // 4)), yaw_rad=0.0,
                       texture="proc/noise/grey/3" if k % 2 else None)
            for k, n in enumerate(names)]
    spec = SceneSpec(style="randomized", objects=objs, table=TableSpec(texture="proc/wood/color/1"))
    built = build_scene(client, spec)
    camera = sample_camera(rng, 224, "plain")
    wrong = []
    for trial in range(8):
        light, looks = _sample_looks(rng, "randomized")
        rgb, _, seg = render(client, camera, built, light=light)
        rgb, _ = apply_looks(rgb, None, looks)
        for o in objs:
            m = seg // 16 == o.id + 1
            # the median pixel of the object (robust to shadows and edges)
            got = nearest_color_name(np.median(rgb[m], axis=0))
            if got != o.color:
                wrong.append((trial, o.color, got))
    assert len(wrong) <= 2, wrong  # at most 2 of 88 renders misread


def test_scene_spec_round_trips_json_and_builds_identically(client):
    import json

    spec = sample_scene_spec(np.random.default_rng(3), (6, 8))
    again = SceneSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again == spec
    built = build_scene(client, spec)
    settle(client, built)
    poses = [built.object_pose(client, o.id) for o in spec.objects]
    client.resetSimulation()
    built2 = build_scene(client, again)
    settle(client, built2)
    np.testing.assert_array_equal(poses, [built2.object_pose(client, o.id) for o in again.objects])


def test_built_scene_parts_are_links_and_objects_rest_without_interpenetration(client):
    rng = np.random.default_rng(11)
    spec = sample_scene_spec(rng, (6, 7), stack_prob=1.0)
    stacked = [o for o in spec.objects if o.spawn_z_m > 0]
    assert len(stacked) == 1  # one object dropped onto another
    built = build_scene(client, spec)
    settle(client, built)
    top = stacked[0]
    if top.id in built.body_of:  # it may slide off its support, but it must rest above the table
        assert client.getBasePositionAndOrientation(built.body_of[top.id])[0][2] > spec.table.top_z
    for o in spec.objects:
        body = built.body_of[o.id]
        assert client.getNumJoints(body) == len(CATEGORIES[o.category].parts) - 1
        assert client.getBasePositionAndOrientation(body)[0][2] > spec.table.top_z - 0.01
    bodies = list(built.body_of.values())
    for i, a in enumerate(bodies):
        for b in bodies[i + 1:]:
            for c in client.getContactPoints(a, b):
                assert c[8] > -0.003  # contact distance: no deep interpenetration


def test_render_camera_geometry_and_segmentation_agree(client):
    """Projected object centres land on their own segment; depth matches the camera distance; K = fov."""
    rng = np.random.default_rng(5)
    spec = sample_scene_spec(rng, (5, 8), categories=["box", "cup", "can", "sponge", "bowl"], stack_prob=0.0)
    built = build_scene(client, spec)
    settle(client, built)
    camera = sample_camera(rng, 224)
    rgb, depth, seg = render(client, camera, built)
    assert rgb.dtype == np.uint8 and rgb.shape == (224, 224, 3) and seg.dtype == np.uint16
    assert depth.dtype == np.float32
    hits = 0
    for o in spec.objects:
        pos = np.array(built.object_pose(client, o.id)[:3])
        top = pos + [0, 0, 0.0]
        u, v = project(camera, top[None])[0]
        if not (2 <= u < 222 and 2 <= v < 222):
            continue
        values = seg[int(v) - 1:int(v) + 2, int(u) - 1:int(u) + 2] // 16 - 1
        assert (values == o.id).any(), (o.category, u, v)
        hits += 1
        pc = np.linalg.inv(camera.T_world_camera) @ np.r_[pos, 1.0]
        assert depth[int(v), int(u)] < pc[2] + 1e-3  # the visible surface is in front of the centre
    assert hits >= 3
    np.testing.assert_allclose(camera.K, intrinsics(224, 224, camera.fov_y_deg))
    assert set(np.unique(seg // 16)) - {0} <= {o.id + 1 for o in spec.objects}


def test_looks_are_deterministic_and_plain_style_is_clean():
    rgb = np.full((32, 32, 3), 128, np.uint8)
    looks = LooksSpec(exposure=1.1, blur_sigma_px=0.7, noise_std=3.0, jpeg_quality=70, seed=4)
    a, _ = apply_looks(rgb, None, looks)
    b, _ = apply_looks(rgb, None, looks)
    np.testing.assert_array_equal(a, b)
    assert a.std() > 0.5
    c, _ = apply_looks(rgb, None, LooksSpec())
    np.testing.assert_array_equal(c, rgb)
    light, _ = _sample_looks(np.random.default_rng(0), "plain")
    assert light == LightSpec()


def test_scenes_contain_same_category_distractors_of_another_colour():
    rng = np.random.default_rng(0)
    other_colour = size_pairs = 0
    for _ in range(60):
        spec = sample_scene_spec(rng)
        for o in spec.objects:
            same = [q for q in spec.objects if q.category == o.category and q.id != o.id]
            other_colour += any(q.color != o.color for q in same)
            size_pairs += o.size_word is not None
    assert other_colour >= 15 and size_pairs >= 3
