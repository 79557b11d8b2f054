"""Physical check of labels with the free-floating gripper (lgdkit.scene.gripper)."""

import numpy as np
import pybullet as p
from pybullet_utils.bullet_client import BulletClient

from lgdkit.scene import (
    LabelConfig,
    SceneSpec,
    build_scene,
    label_grasps,
    render,
    sample_camera,
    settle,
)
from lgdkit.scene.builder import ObjectSpec
from lgdkit.scene.gripper import grasp_to_world, lift_test


def test_labelled_grasps_lift_the_object_and_misplaced_ones_do_not():
    c = BulletClient(p.DIRECT)
    try:
        objs = [ObjectSpec(id=0, category="box", color="red", scale=1.0, shape_seed=1, xy_m=(0.02, -0.01),
                           yaw_rad=0.4),
                ObjectSpec(id=1, category="marker", color="blue", scale=1.0, shape_seed=2, xy_m=(-0.08, 0.06),
                           yaw_rad=-0.3)]
        spec = SceneSpec(style="plain", objects=objs)
        built = build_scene(c, spec)
        settle(c, built)
        camera = sample_camera(np.random.default_rng(0), 224, "plain")
        _, depth, seg = render(c, camera, built)
        state = c.saveState()
        px_per_m = camera.pixels_per_metre(float(np.median(depth[seg // 16 == 1])))
        cfg = LabelConfig(jaw_px=0.02 * px_per_m, margin_px=0.008 * px_per_m, max_open_px=0.085 * px_per_m)
        for oid in (0, 1):
            om = seg // 16 == oid + 1
            lab = label_grasps(om, om, seg == 0, np.random.default_rng(oid), cfg)
            assert len(lab.grasps) >= 2
            g = lab.grasps[0]
            centre, axis, width = grasp_to_world(g, camera, depth)
            pos = np.array(c.getBasePositionAndOrientation(built.body_of[oid])[0])
            assert np.linalg.norm(centre[:2] - pos[:2]) < 0.03 and abs(axis[2]) < 1e-9 and 0.01 < width < 0.09
            assert lift_test(c, built, camera, depth, g, oid)
            c.restoreState(state)
            beside = np.r_[g[0] + 1.5 * g[2], g[1:]]  # moved sideways along its axis, off the object
            assert not lift_test(c, built, camera, depth, beside, oid)
            c.restoreState(state)
    finally:
        c.disconnect()
