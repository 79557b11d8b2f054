"""Robot profiles: every value is checked at load, by type and range, with one sentence naming the key.

The property tests corrupt the shipped profile at random (wrong types, NaN, infinities, zeros, negatives,
scaled, truncated or extended lists, 1..3 keys at once): each corruption is either refused with an
``LgdkitError`` or loads into a profile whose limits all hold (checked here independently of the loader).
"""

import copy
import dataclasses
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import tomllib
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from lgdkit.backends import create_robot
from lgdkit.backends.config import _SECTIONS, GripperConfig, WorkspaceConfig, load_profile, profile_from_dict
from lgdkit.cli import main
from lgdkit.errors import BackendError, InputError, LgdkitError

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
URDF = str(ROBOTS / "iiwa_2f85.urdf")


def _valid() -> dict:
    data = tomllib.loads((ROBOTS / "iiwa_2f85_sim.toml").read_text())
    data["arm"]["urdf"] = URDF  # absolute, so a copy loads from any directory
    return data


VALID = _valid()
KEYS = [(s, f.name) for s, cls in _SECTIONS.items() for f in dataclasses.fields(cls)] + [(None, "name")]


# -- a TOML writer for the corrupted documents (tomllib only reads) -------------------------------------
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def _dumps(data: dict) -> str:
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for name, table in data.items():
        if isinstance(table, dict):
            lines.append(f"[{name}]")
            lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def test_toml_writer_round_trips_the_shipped_profile():
    assert tomllib.loads(_dumps(VALID)) == VALID
    assert load_profile(_write(_dumps(VALID))).arm.joint_names == VALID["arm"]["joint_names"]


def _write(text: str) -> Path:
    f = tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False, dir=tempfile.gettempdir())
    with f:
        f.write(text)
    return Path(f.name)


# -- corruptions ----------------------------------------------------------------------------------------
text = st.text(st.characters(min_codepoint=32, max_codepoint=0x2FF), max_size=12)
any_float = st.floats(allow_nan=True, allow_infinity=True)
scalar = st.one_of(any_float, st.integers(-(2 ** 63), 2 ** 63 - 1), st.booleans(), text,
                   st.sampled_from(["85 mm", "", "nan", "gripper_tcp", "lbr_iiwa_joint_1", "fixed", "scene"]))
value = st.one_of(scalar, st.lists(scalar, max_size=9), st.lists(any_float, min_size=3, max_size=8),
                  st.lists(st.lists(any_float, min_size=3, max_size=4), min_size=3, max_size=4),
                  st.dictionaries(st.sampled_from(["a", "x"]), st.integers(), max_size=2))
# Mild factors keep many values in range (so both outcomes are exercised), harsh ones break them.
factor = st.one_of(st.sampled_from([0.5, 0.9, 1.1, 2.0]),
                   st.sampled_from([-1.0, 0.0, 1e-12, 10.0, 1e6, 1e300, math.nan, math.inf, -math.inf]))


@st.composite
def corruption(draw):
    """(section, key, new value): replaced outright, or the current value scaled or its list edited."""
    section, key = draw(st.sampled_from(KEYS))
    table = VALID if section is None else VALID.get(section, {})
    default = {f.name: f for f in dataclasses.fields(_SECTIONS[section])}[key] if section else None
    current = table.get(key)
    if current is None and default is not None:
        current = default.default if default.default is not dataclasses.MISSING else default.default_factory()
    how = draw(st.sampled_from(["replace", "scale", "scale", "edit", "edit"]))
    if how == "scale" and isinstance(current, (int, float)) and not isinstance(current, bool):
        new = current * draw(factor)
        return section, key, int(new) if isinstance(current, int) and math.isfinite(new) else new
    if how == "edit" and isinstance(current, list) and current and not isinstance(current[0], list):
        new = list(current)
        op = draw(st.sampled_from(["set", "drop", "append", "scale_all"]))
        i = draw(st.integers(0, len(new) - 1))
        if op == "set":
            new[i] = draw(scalar)
        elif op == "drop":
            del new[i]
        elif op == "append":
            new.append(draw(scalar))
        elif all(isinstance(v, (int, float)) for v in new):
            f = draw(factor)
            new = [v * f for v in new]
        return section, key, new
    return section, key, draw(value)


def _apply(changes) -> dict:
    data = copy.deepcopy(VALID)
    for section, key, new in changes:
        (data if section is None else data.setdefault(section, {}))[key] = new
    return data


def _assert_limits_hold(prof) -> None:
    """What a loaded profile must satisfy, written without the loader's code."""
    for section in _SECTIONS:
        for name, v in dataclasses.asdict(getattr(prof, section)).items():
            if (section, name) == ("can", "fd"):
                assert isinstance(v, bool)
                continue
            if (section, name) == ("can", "bus_options"):
                assert isinstance(v, dict) and all(isinstance(k, str) for k in v)
                continue
            flat = np.asarray(v, dtype=object).ravel() if isinstance(v, list) else [v]
            for x in flat:
                assert not isinstance(x, bool), (section, name, v)
                if isinstance(x, (int, float)):
                    assert math.isfinite(x), (section, name, v)
                else:
                    assert isinstance(x, str) or x is None, (section, name, v)
    a, w, g, c = prof.arm, prof.workspace, prof.gripper, prof.can
    n = len(a.joint_names)
    assert n >= 1 and len(set(a.joint_names)) == n
    for key in ("home_rad", "position_min_rad", "position_max_rad", "velocity_max_rad_s", "acceleration_max_rad_s2",
                "jerk_max_rad_s3"):
        assert len(getattr(a, key)) == n
    lim = prof.joint_limits()
    assert np.all(lim.position_min_rad < lim.position_max_rad)
    assert np.all(lim.velocity_max_rad_s > 0) and np.all(lim.acceleration_max_rad_s2 > 0)
    assert np.all(lim.jerk_max_rad_s3 > 0)
    assert lim.contains(np.array(a.home_rad))
    assert a.control_rate_hz > 0 and 0 < a.speed_scale <= 1 and 0 < a.approach_speed_scale <= 1
    assert 0 < a.tracking_tolerance_rad <= 0.5
    assert len(w.min_xyz_m) == len(w.max_xyz_m) == 3 and all(lo < hi for lo, hi in zip(w.min_xyz_m, w.max_xyz_m))
    assert 0 < g.stroke_m and 0 < g.default_force_n <= g.max_force_n and g.speed_m_s > 0 and g.settle_timeout_s > 0
    assert isinstance(c.node_id, int) and 1 <= c.node_id <= 15 and isinstance(c.bitrate, int) and c.bitrate > 0
    assert c.ack_timeout_s > 0 and c.status_timeout_s > 0 and c.heartbeat_timeout_s > 0
    assert prof.sim.time_step_s > 0 and prof.sim.solver_iterations >= 1
    assert isinstance(prof.camera.width_px, int) and prof.camera.width_px >= 1 and prof.camera.height_px >= 1
    assert Path(prof.urdf_path).is_file()


def _load_or_refuse(load) -> str:
    """'loaded' or 'refused'; anything but an LgdkitError fails the test, and so does a multi-line message."""
    try:
        prof = load()
    except LgdkitError as err:
        msg = str(err)
        assert msg and "\n" not in msg and "Traceback" not in msg, msg
        return "refused"
    _assert_limits_hold(prof)
    return "loaded"


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(corruption(), min_size=1, max_size=3))
def test_random_corruptions_load_valid_or_are_refused(changes):
    path = _write(_dumps(_apply(changes)))
    try:
        event(_load_or_refuse(lambda: load_profile(path)))
    finally:
        path.unlink()


python_value = st.one_of(value, st.none(), st.integers(-(10 ** 400), 10 ** 400), st.tuples(st.floats()),
                         st.lists(st.none(), max_size=3))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(KEYS), python_value), min_size=1, max_size=3))
def test_random_python_values_load_valid_or_are_refused(changes):
    """The same through ``profile_from_dict``, with values TOML cannot hold (None, tuples, huge ints)."""
    data = _apply([(s, k, v) for (s, k), v in changes])
    event(_load_or_refuse(lambda: profile_from_dict(data, ROBOTS, "corrupt")))


@pytest.mark.parametrize("section, key, new", [
    ("arm", "speed_scale", 0.3), ("arm", "control_rate_hz", 500), ("gripper", "stroke_m", 0.05),
    ("gripper", "default_force_n", 100.0), ("workspace", "min_xyz_m", [0.2, -0.5, 0.05]), ("can", "node_id", 15),
    ("can", "status_timeout_s", 1), ("arm", "home_rad", [0, 0, 0, 0, 0, 0, 0]),
])
def test_valid_edits_load(section, key, new):
    """Values inside their ranges load (ints where floats are expected become floats)."""
    prof = profile_from_dict(_apply([(section, key, new)]), ROBOTS, "edited")
    got = getattr(getattr(prof, section), key)
    assert got == new and type(got) is type(float(new) if isinstance(new, int) and key != "node_id" else new) \
        or isinstance(new, list)
    _assert_limits_hold(prof)


# -- the reported cases ---------------------------------------------------------------------------------
def _profile_with(section, key, text_value) -> Path:
    doc = _dumps(_apply([(section, key, "__X__")])).replace('"__X__"', text_value)
    return _write(doc)


@pytest.mark.parametrize("section, key, toml, names", [
    ("workspace", "min_xyz_m", "[nan, nan, nan]", "workspace.min_xyz_m must be a finite number"),
    ("workspace", "max_xyz_m", "[1.0, 0.55, 0.01]", "positive volume"),
    ("workspace", "max_xyz_m", "[1.0, 0.55]", "workspace.max_xyz_m must hold 3"),
    ("gripper", "max_force_n", "nan", "gripper.max_force_n must be a finite number"),
    ("gripper", "default_force_n", "120.0", "gripper.default_force_n (120 N) exceeds gripper.max_force_n"),
    ("gripper", "default_force_n", "0", "gripper.default_force_n must be > 0"),
    ("gripper", "stroke_m", '"85 mm"', "gripper.stroke_m must be a number > 0 and <= 1, got '85 mm'"),
    ("gripper", "stroke_m", "0.0", "gripper.stroke_m must be > 0"),
    ("can", "fd", '"yes"', "can.fd must be true or false"),
    ("can", "data_bitrate", "0", "can.data_bitrate must be > 0"),
    ("can", "bus_options", "[1, 2]", "can.bus_options must be a table"),
    ("gripper", "settle_timeout_s", "-1", "gripper.settle_timeout_s must be > 0"),
    ("arm", "home_rad", '["a"]', "arm.home_rad must be a list of numbers, got ['a']"),
    ("arm", "velocity_max_rad_s", "[1.71, 1.71, 1.75, 2.27, 2.44, 3.14, 0.0]", "arm.velocity_max_rad_s must be > 0"),
    ("arm", "acceleration_max_rad_s2", "[4, 4, 4, 5, 6, 8, inf]", "arm.acceleration_max_rad_s2 must be a finite"),
    ("arm", "jerk_max_rad_s3", "[40, 40, 40, 50, 60, 80, -80]", "arm.jerk_max_rad_s3 must be > 0"),
    ("arm", "jerk_max_rad_s3", "[40, 40]", "arm.jerk_max_rad_s3 has 2 values for 7 joints"),
    ("arm", "control_rate_hz", "0", "arm.control_rate_hz must be > 0"),
    ("arm", "tcp_link", '"tool0"', "arm.tcp_link: iiwa_2f85.urdf has no link 'tool0'"),
    ("arm", "urdf", '"missing.urdf"', "arm.urdf:"),
    ("arm", "joint_names", '["lbr_iiwa_joint_1", "lbr_iiwa_joint_2", "lbr_iiwa_joint_3", "lbr_iiwa_joint_4", '
     '"lbr_iiwa_joint_5", "lbr_iiwa_joint_6", "lbr_iiwa_joint_77"]', "has no joint 'lbr_iiwa_joint_77'"),
    ("arm", "joint_names", '["lbr_iiwa_joint_1", "lbr_iiwa_joint_2", "lbr_iiwa_joint_3", "lbr_iiwa_joint_4", '
     '"lbr_iiwa_joint_5", "lbr_iiwa_joint_6", "gripper_finger_left_joint"]', "is not a revolute joint"),
    ("gripper", "finger_joint_names", '["gripper_finger_left_joint", "lbr_iiwa_joint_7"]', "no prismatic joint"),
    ("can", "node_id", "0", "can.node_id must be >= 1 and <= 15, got 0"),
    ("can", "node_id", "16", "can.node_id must be >= 1 and <= 15, got 16"),
    ("can", "node_id", "1.5", "can.node_id must be an integer"),
    ("can", "node_id", "true", "can.node_id must be an integer"),
    ("can", "ack_timeout_s", "0", "can.ack_timeout_s must be > 0"),
    ("can", "heartbeat_timeout_s", "inf", "can.heartbeat_timeout_s must be a finite number"),
    ("can", "status_timeout_s", "nan", "can.status_timeout_s must be a finite number"),
    ("sim", "time_step_s", "0", "sim.time_step_s must be > 0"),
    ("camera", "source", '"webcam"', "camera.source must be one of scene, fixed"),
    ("camera", "K", "[[240, 0, 112], [0, 240, 112], [0, 0, 1]]", "camera.K must be given with source"),
])
def test_reported_bad_values_are_one_line_naming_the_key(section, key, toml, names):
    path = _profile_with(section, key, toml)
    try:
        with pytest.raises(BackendError) as info:
            load_profile(path)
    finally:
        path.unlink()
    msg = str(info.value)
    assert names in msg and "\n" not in msg and msg.startswith(f"Robot profile {path}: ")


def test_structure_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('gripper = 5\n')
    with pytest.raises(InputError, match=r"\[gripper\] must be a table"):
        load_profile(bad)
    bad.write_text("[arm]\n" + "a = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(InputError):
        load_profile(bad)
    bad.write_bytes(b"[arm]\nurdf = \"\xff\"\n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_profile(bad)


def test_sections_are_checked_in_code_too():
    """The mechanism is on the dataclasses: building or replacing a section checks it."""
    with pytest.raises(BackendError, match="gripper.max_force_n must be a finite number"):
        GripperConfig(max_force_n=float("nan"))
    ws = WorkspaceConfig()
    with pytest.raises(BackendError, match="positive volume"):
        dataclasses.replace(ws, max_xyz_m=list(ws.min_xyz_m))
    prof = load_profile("iiwa_2f85_sim")
    with pytest.raises(BackendError, match="can.node_id"):
        dataclasses.replace(prof.can, node_id=99)
    with pytest.raises(BackendError, match="arm.tcp_link"):
        dataclasses.replace(prof, arm=dataclasses.replace(prof.arm, tcp_link="tool0"))
    assert load_profile("iiwa_2f85_sim_fixed_camera").camera.source == "fixed"


def test_cli_refuses_a_bad_profile_in_one_line(tmp_path, capsys):
    path = _profile_with("gripper", "max_force_n", "nan")
    try:
        code = main(["grasp", "--robot", str(path), "--detector", "oracle", "pick up the mug"])
    finally:
        path.unlink()
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "gripper.max_force_n" in err, err


def test_a_nan_force_limit_no_longer_lets_120_n_through(tmp_path):
    """The reported consequence: with max_force_n = nan the profile loaded and a 120 N grip was accepted."""
    path = _profile_with("gripper", "max_force_n", "nan")
    try:
        with pytest.raises(BackendError):
            create_robot("fake", profile=str(path))
    finally:
        path.unlink()


def test_checked_limits_cannot_be_reassigned():
    prof = load_profile("iiwa_2f85_sim")
    with pytest.raises(dataclasses.FrozenInstanceError):
        prof.gripper.max_force_n = float("nan")
