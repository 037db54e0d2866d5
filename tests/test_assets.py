"""Assets: every robot alone and in the scene compiles and stays finite and within limits under position control."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim.assets import ASSETS_DIR, ROBOTS, arm_spec, asset_path, avatar_spec, load_scene_spec, robot_spec

STEPS = 10_000
HINGE_TOL_RAD = 0.05
SLIDE_TOL_M = 0.01
RAMP_S = 2.0  # targets blend in from the initial pose over this time [s]
SINE_HZ = 0.15

SPECS = {
    "arm7": arm_spec,
    "avatar": avatar_spec,
    "scene+arm7": lambda: load_scene_spec("arm7"),
    "scene+avatar": lambda: load_scene_spec("avatar"),
}


def _initial_state(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    return data


def _actuated_qpos(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    return data.qpos[model.jnt_qposadr[model.actuator_trnid[:, 0]]].copy()


def _goal(model: mujoco.MjModel, kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Actuator targets ``center + amplitude * sin(2 pi f t + phase)``: (center, amplitude, phase).

    "fixed": a pose at 30 % of each range; "sine": a slow sinusoid over 90 % of each range.
    """
    lo, hi = model.actuator_ctrlrange.T
    if kind == "fixed":
        return lo + 0.3 * (hi - lo), np.zeros(model.nu), np.zeros(model.nu)
    phase = np.linspace(0.0, 2.0 * np.pi, model.nu, endpoint=False)
    return 0.5 * (lo + hi), 0.45 * (hi - lo), phase


def _limited(model: mujoco.MjModel, kind: mujoco.mjtJoint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(qpos addresses, lower, upper) of the limited joints of one type."""
    joints = np.where((model.jnt_type == kind) & (model.jnt_limited == 1))[0]
    return model.jnt_qposadr[joints], model.jnt_range[joints, 0], model.jnt_range[joints, 1]


@pytest.mark.parametrize("kind", ["fixed", "sine"])
@pytest.mark.parametrize("name", list(SPECS))
def test_position_control_is_stable(name: str, kind: str) -> None:
    model = SPECS[name]().compile()
    data = _initial_state(model)
    start = _actuated_qpos(model, data)
    center, amplitude, phase = _goal(model, kind)
    hinge_adr, hinge_lo, hinge_hi = _limited(model, mujoco.mjtJoint.mjJNT_HINGE)
    slide_adr, slide_lo, slide_hi = _limited(model, mujoco.mjtJoint.mjJNT_SLIDE)
    worst_hinge = worst_slide = 0.0
    for _ in range(STEPS):
        blend = min(data.time / RAMP_S, 1.0)
        blend = blend * blend * (3.0 - 2.0 * blend)
        goal = center + amplitude * np.sin(2.0 * np.pi * SINE_HZ * data.time + phase)
        data.ctrl[:] = start + blend * (goal - start)
        mujoco.mj_step(model, data)
        q = data.qpos
        worst_hinge = max(worst_hinge, np.max(hinge_lo - q[hinge_adr], initial=0.0),
                          np.max(q[hinge_adr] - hinge_hi, initial=0.0))
        worst_slide = max(worst_slide, np.max(slide_lo - q[slide_adr], initial=0.0),
                          np.max(q[slide_adr] - slide_hi, initial=0.0))
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all(), f"{name}/{kind}: NaN in the state"
    assert worst_hinge < HINGE_TOL_RAD, f"{name}/{kind}: a hinge went {worst_hinge:.3f} rad past its limit"
    assert worst_slide < SLIDE_TOL_M, f"{name}/{kind}: a slide went {worst_slide:.4f} m past its limit"
    if kind == "fixed":  # after the ramp and 18 s of hold the pose is reached
        np.testing.assert_allclose(_actuated_qpos(model, data), data.ctrl, atol=0.02)


def test_bare_scene_has_camera_light_and_no_shadows() -> None:
    model = load_scene_spec(None).compile()
    assert model.nq == 0 and model.nu == 0
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "perception") >= 0
    assert model.nlight >= 1 and not model.light_castshadow.any()
    assert np.all(model.mat_reflectance == 0.0)
    for name in ("floor", "table_top"):
        geom = model.geom(name)
        assert (geom.contype[0], geom.conaffinity[0], geom.group[0]) == (1, 1, 0)


def test_arm_names_and_collision_convention() -> None:
    model = load_scene_spec("arm7").compile()
    for name in ("finger_left", "finger_right"):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) >= 0
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee") >= 0
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "arm_base")
    robot_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] >= base]
    assert len(robot_geoms) > 10
    for g in robot_geoms:
        assert (model.geom_group[g], model.geom_contype[g], model.geom_conaffinity[g]) == (1, 1, 3)
    assert model.nu == 9 and model.njnt == 9  # 7 arm hinges + 2 finger slides, all actuated
    assert model.jnt_limited.all()


def test_arm_is_mounted_on_the_table_facing_the_human() -> None:
    model = load_scene_spec("arm7").compile()
    data = _initial_state(model)
    np.testing.assert_allclose(data.xpos[model.body("arm_base").id], [1.10, 0.0, 0.75], atol=1e-9)
    x_axis_world = data.xmat[model.body("arm_base").id].reshape(3, 3)[:, 0]
    np.testing.assert_allclose(x_axis_world, [-1.0, 0.0, 0.0], atol=1e-6)
    assert data.site_xpos[model.site("ee").id][0] < 1.10  # the home pose reaches towards the human


def test_avatar_sites_size_and_actuators() -> None:
    model = avatar_spec().compile()
    data = _initial_state(model)
    for site in ("pelvis", "head", "left_hand", "right_hand", "left_elbow", "right_elbow", "left_knee",
                 "right_knee", "left_foot", "right_foot"):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) >= 0, site
    hinges = np.where(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)[0]
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert sorted(model.actuator_trnid[:, 0]) == sorted(hinges)
    top = max(data.geom_xpos[g][2] + model.geom_size[g][0] for g in range(model.ngeom)
              if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE)
    assert 1.6 < top < 1.8  # adult height [m]
    assert 60.0 < model.body_subtreemass[model.body("pelvis").id] < 90.0  # [kg]
    assert np.all(model.geom_group == 4) and not model.geom_contype.any()


@pytest.mark.parametrize("bad", ["ur5", "Avatar", ""])
def test_unknown_robot_lists_valid_names(bad: str) -> None:
    with pytest.raises(ValueError, match="arm7, panda, avatar"):
        load_scene_spec(bad)
    with pytest.raises(ValueError, match="arm7, panda, avatar"):
        robot_spec(bad)


def test_asset_paths() -> None:
    for name in ("scene", *(r for r in ROBOTS if r != "panda")):  # the Panda is built, not a file
        assert asset_path(name).is_file() and asset_path(name).parent == ASSETS_DIR
    with pytest.raises(ValueError, match="scene, arm7, avatar"):
        asset_path("table")
