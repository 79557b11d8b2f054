"""The object and scene library (pybullet), shared by the synthetic data engine and the sim backend.

Always pass an explicit client: ``BulletClient(pybullet.DIRECT)`` from ``pybullet_utils.bullet_client``.

World frame: z up, table top at ``spec.table.top_z`` (0.0 m by default), workspace centred on the origin
(objects within +-0.13 m). Camera frames are OpenCV (x right, y down, z forward); pixel coordinates are
continuous (pixel (i, j) covers [i, i+1] x [j, j+1]), as in ``lgdkit.geometry``.

Library (``objects``)::

    CATEGORIES: dict[str, CategorySpec]      27 categories; CategorySpec(name, noun, parts, grasp_part, split,
                                             mesh, ...); .grasp_part_index = the part object-level prompts target
    default_split() -> {"base": [...], "new": [...]}      fixed ~70/30 category split
    make_parts(category, shape_seed, scale) -> [PartGeometry(name, prims)]   primitive geometry per part
    COLORS / COLOR_NAMES (``colors``): 11 colour names -> albedo; nearest_color_name(rgb) classifies a pixel

Scenes (``builder``)::

    sample_scene_spec(rng, n_objects=(1, 8), style="randomized"|"plain", categories=None,
                      require_one_of=None, pair_prob=0.6, stack_prob=0.25) -> SceneSpec
        SceneSpec(style, objects=[ObjectSpec(id, category, color, scale, shape_seed, xy_m, yaw_rad,
                  accent_color, texture, size_word, spawn_z_m)], table=TableSpec, background_*, light=LightSpec,
                  looks=LooksSpec); .to_dict() / SceneSpec.from_dict(d) are JSON-able
    build_scene(client, spec) -> BuiltScene   adds table, floor and objects (does not reset the client)
        BuiltScene.body_of {object id -> body id}, .object_of_body, .table_body, .floor_body,
        .link_of_part(k) = k - 1 (part 0 is the base link -1), .part_of_link(l), .object_pose(client, id)
    settle(client, built, max_steps=240) -> steps   steps until at rest (sleep check every 24 steps);
        objects that fell off the table are removed

Camera (``camera``)::

    CameraSpec(K 3x3, T_world_camera 4x4, width, height, near, far); .to_dict(), .pixels_per_metre(depth)
    sample_camera(rng, size=224, style="randomized", table_top_z=0.0) -> CameraSpec   (height/tilt/fov jitter)
    render(client, camera, built=None, light=None) -> (rgb uint8 [H,W,3], depth float32 [H,W] metres,
        seg uint16 [H,W] = (object_id + 1) * 16 + part_index, 0 = nothing)
    apply_looks(rgb, depth, spec.looks) -> (rgb, depth)   exposure, gamma, blur, noise, JPEG; depth noise
    project(camera, points_world [N,3]) -> [N,2] pixels

Prompts (``prompts``)::

    TEMPLATES (32, for training) / HELDOUT_TEMPLATES (8, evaluation only): {template_id: text}
    make_prompt(rng, spec, target_object_id, part | None, templates="train"|"heldout")
        -> (text, template_id) or None when the object cannot be named unambiguously
    referring_expression(rng, spec, object_id) -> "[size] [colour] noun" | None
    resolve_reference(text, spec, category) -> [object ids the text could mean]

Grasp labels (``grasps``)::

    label_grasps(part_mask, object_mask, free_mask | None, rng, config=LabelConfig(...)) -> GraspLabels(grasps float32
        [N,5] (x, y, w, h, theta_rad), score [N] (T~), contacts [N,2,2], cos_alpha [N,2], ...)

Physical check (``gripper``)::

    lift_test(client, built, camera, depth, grasp [5], target_object_id, GripperConfig()) -> bool
        free-floating two-finger gripper: open to w, descend top-down, close (force limit), lift 10 cm
    grasp_to_world(grasp, camera, depth) -> (centre [3], closing axis [3], width_m)
"""

from lgdkit.scene.builder import (
    STYLES,
    BuiltScene,
    LightSpec,
    LooksSpec,
    ObjectSpec,
    SceneSpec,
    TableSpec,
    build_scene,
    sample_scene_spec,
    settle,
)
from lgdkit.scene.camera import CameraSpec, apply_looks, project, render, sample_camera
from lgdkit.scene.colors import COLOR_NAMES, COLORS, nearest_color_name
from lgdkit.scene.grasps import GraspLabels, LabelConfig, label_grasps
from lgdkit.scene.objects import CATEGORIES, CategorySpec, default_split, make_parts
from lgdkit.scene.prompts import (
    HELDOUT_TEMPLATES,
    TEMPLATES,
    make_prompt,
    referring_expression,
    resolve_reference,
)

__all__ = [
    "BuiltScene", "CATEGORIES", "COLORS", "COLOR_NAMES", "CameraSpec", "CategorySpec", "GraspLabels",
    "HELDOUT_TEMPLATES", "LabelConfig", "LightSpec", "LooksSpec", "ObjectSpec", "STYLES", "SceneSpec",
    "TEMPLATES", "TableSpec", "apply_looks", "build_scene", "default_split", "label_grasps", "make_parts",
    "make_prompt", "nearest_color_name", "project", "referring_expression", "render", "resolve_reference",
    "sample_camera", "sample_scene_spec", "settle",
]
