"""Export to the tracking frameworks' formats (``br_sdk.export_motion``, ``br-sdk convert``), read back by hand from
each framework's documented layout (numpy / csv module), against an independent MuJoCo FK and finite differences."""
from __future__ import annotations

import csv
import json
import math

import mujoco
import numpy as np
import pytest
from conftest import robot_or_skip

import br_sdk
from br_sdk.core.motion_types import RobotMotion
from br_sdk.formats import FORMATS, export_motion
from br_sdk.formats.track import so3_derivative

YAW_RATE = 0.8  # rad/s about world z
SPEED = 0.3  # m/s along x
DURATION = 2.0  # s


@pytest.fixture(scope="module")
def g1(tmp_path_factory):
    from br_sdk.robots import registry

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("BR_SDK_HOME", str(tmp_path_factory.mktemp("home")))
        emb = registry.get_robot("unitree_g1")
        cached = dict(registry._CACHE)
    return emb, cached


@pytest.fixture
def emb(g1):
    """G1, also left in the registry's cache so the CLI does not compile it again."""
    from br_sdk.robots import registry

    registry._CACHE.update(g1[1])
    return g1[0]


def joint_value(t: np.ndarray, j: int) -> np.ndarray:
    """Joint j at times t: a per-joint offset (0.01 j rad, so the order is visible) plus a slow sine."""
    return 0.01 * j + 0.15 * np.sin(2.0 * t + 0.3 * j)


def root_at(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root position [T, 3] (constant speed along x, 0.75 m high) and quaternion wxyz [T, 4] (yaw about z)."""
    pos = np.stack([SPEED * t, 0.05 + 0 * t, 0.75 + 0 * t], axis=1)
    yaw = YAW_RATE * t
    return pos, np.stack([np.cos(yaw / 2), 0 * t, 0 * t, np.sin(yaw / 2)], axis=1)


def make_motion(emb, fps: float) -> RobotMotion:
    t = np.arange(round(DURATION * fps) + 1) / fps
    pos, quat = root_at(t)
    dof = np.stack([joint_value(t, j) for j in range(emb.dof)], axis=1)
    return RobotMotion(root_pos=pos, root_quat=quat, dof_pos=dof, fps=fps, joint_names=emb.joint_names,
                       robot=emb.name, spec_sha256=emb.spec_sha256)


def by_hand_qpos(motion: RobotMotion, fps_out: float) -> np.ndarray:
    """The motion resampled independently: joints and root position by np.interp of the stored (float32) samples,
    the yaw (a fixed axis, so slerp is linear in the angle) from the stored quaternions."""
    t_in = np.arange(motion.num_frames) / motion.fps
    n = math.floor((motion.num_frames - 1) * fps_out / motion.fps + 1e-9) + 1
    t = np.arange(n) / fps_out
    interp = lambda a: np.stack([np.interp(t, t_in, a[:, i].astype(np.float64)) for i in range(a.shape[1])], 1)  # noqa: E731
    q = motion.root_quat.astype(np.float64)
    yaw = np.unwrap(2 * np.arctan2(q[:, 3], q[:, 0]))
    y = np.interp(t, t_in, yaw)
    quat = np.stack([np.cos(y / 2), 0 * y, 0 * y, np.sin(y / 2)], axis=1)
    return np.concatenate([interp(motion.root_pos), quat, interp(motion.dof_pos)], axis=1)


def mj_fk(model, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    data = mujoco.MjData(model)
    pos, quat = [], []
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        pos.append(data.xpos.copy())
        quat.append(data.xquat.copy())
    return np.array(pos), np.array(quat)


def central(x: np.ndarray, dt: float) -> np.ndarray:
    """Central differences at the interior frames [1:-1]."""
    return (x[2:] - x[:-2]) / (2 * dt)


def load_plain(path):
    d = np.load(path, allow_pickle=False)
    assert all(d[k].dtype != object for k in d.files)
    return d


def body_names(model) -> list[str]:
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(model.nbody)]


def test_csv_is_xyzw_in_the_joint_order_at_the_source_rate(emb, tmp_path):
    motion = make_motion(emb, 30.0)
    out = export_motion(motion, None, "csv", tmp_path / "m.csv")
    with open(out, newline="") as f:
        rows = np.array([[float(v) for v in r] for r in csv.reader(f)])
    assert rows.shape == (motion.num_frames, 3 + 4 + emb.dof)  # no header, one row per source frame
    t = np.arange(motion.num_frames) / 30.0
    pos, _ = root_at(t)
    np.testing.assert_allclose(rows[:, :3], pos, atol=1e-6)
    yaw = YAW_RATE * t
    np.testing.assert_allclose(rows[:, 3:7], np.stack([0 * t, 0 * t, np.sin(yaw / 2), np.cos(yaw / 2)], 1), atol=1e-6)
    for j in range(emb.dof):
        np.testing.assert_allclose(rows[:, 7 + j], joint_value(t, j), atol=1e-6)


def test_csv_fps_resamples(emb, tmp_path):
    out = export_motion(make_motion(emb, 30.0), emb, "csv", tmp_path / "m.csv", fps=50)
    assert len(np.loadtxt(out, delimiter=",")) == 101


@pytest.mark.parametrize("fmt", ["mjlab-npz", "beyondmimic-npz"])
@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_tracking_npz_round_trip(emb, tmp_path, fmt, fps):
    motion = make_motion(emb, fps)
    d = load_plain(export_motion(motion, "unitree_g1", fmt, tmp_path / "m.npz"))
    assert d["fps"].shape == (1,) and d["fps"][0] == 50
    n = round(DURATION * 50) + 1
    assert d["joint_pos"].shape == (n, emb.dof)
    cols = [emb.joint_names.index(n) for n in d["joint_names"].tolist()]  # file column -> description column
    assert sorted(cols) == list(range(emb.dof))
    assert (cols == sorted(cols)) == (fmt == "mjlab-npz")  # BeyondMimic: Isaac Lab's joint order, not ours
    names = d["body_names"].tolist()
    moving = [b for b in range(1, emb.model.nbody) if emb.model.body_jntnum[b] > 0]  # G1: every joint a DoF
    assert sorted(names) == sorted(body_names(emb.model)[b] for b in moving)  # the articulated bodies only
    assert names[0] == "pelvis" and "imu_in_torso" not in names and "left_rubber_hand" not in names
    rows = [body_names(emb.model).index(n) for n in names]  # model body of each file row

    qpos = by_hand_qpos(motion, 50.0)
    np.testing.assert_allclose(d["joint_pos"], qpos[:, 7:][:, cols], atol=1e-6)
    xpos, xquat = mj_fk(emb.model, qpos)
    xpos, xquat = xpos[:, rows], xquat[:, rows]
    np.testing.assert_allclose(d["body_pos_w"], xpos, atol=1e-6)
    sign = np.sign(np.sum(d["body_quat_w"] * xquat, axis=-1, keepdims=True))
    np.testing.assert_allclose(d["body_quat_w"] * sign, xquat, atol=1e-6)
    t = np.arange(n) / 50.0
    np.testing.assert_allclose(d["body_quat_w"][:, 0],  # wxyz: the root's yaw about z in the last component
                               np.stack([np.cos(YAW_RATE * t / 2), 0 * t, 0 * t, np.sin(YAW_RATE * t / 2)], 1),
                               atol=1e-6)

    dt = 1 / 50.0
    np.testing.assert_allclose(d["joint_vel"][1:-1], central(qpos[:, 7:][:, cols], dt), atol=1e-4)
    np.testing.assert_allclose(d["body_lin_vel_w"][1:-1], central(xpos, dt), atol=1e-4)
    np.testing.assert_allclose(d["body_lin_vel_w"][:, 0], np.tile([SPEED, 0, 0], (n, 1)), atol=1e-4)
    np.testing.assert_allclose(d["body_ang_vel_w"][:, 0], np.tile([0, 0, YAW_RATE], (n, 1)), atol=1e-4)
    # every body: world-frame SO(3) central difference of the independent FK orientations, by hand with scipy
    from scipy.spatial.transform import Rotation

    r = Rotation.from_quat(xquat.reshape(-1, 4), scalar_first=True)
    r = r.as_matrix().reshape(n, -1, 3, 3)
    rel = np.einsum("tbij,tbkj->tbik", r[2:], r[:-2])
    w = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(n - 2, -1, 3) / (2 * dt)
    np.testing.assert_allclose(d["body_ang_vel_w"][1:-1], w, atol=1e-4)


def test_holosoma_npz_has_full_qpos_qvel_and_the_world_body(emb, tmp_path):
    motion = make_motion(emb, 30.0)
    d = load_plain(export_motion(motion, emb, "holosoma-npz", tmp_path / "m.npz"))
    n = round(DURATION * 50) + 1
    assert d["fps"].tolist() == [50]
    assert d["joint_pos"].shape == (n, 7 + emb.dof) and d["joint_vel"].shape == (n, 6 + emb.dof)
    qpos = by_hand_qpos(motion, 50.0)
    np.testing.assert_allclose(d["joint_pos"], qpos, atol=1e-6)  # root xyz, root quat wxyz, joints
    np.testing.assert_allclose(d["joint_vel"][:, :3], np.tile([SPEED, 0, 0], (n, 1)), atol=1e-4)
    np.testing.assert_allclose(d["joint_vel"][:, 3:6], np.tile([0, 0, YAW_RATE], (n, 1)), atol=1e-4)
    np.testing.assert_allclose(d["joint_vel"][1:-1, 6:], central(qpos[:, 7:], 1 / 50), atol=1e-4)
    assert d["body_names"].tolist() == body_names(emb.model) and d["body_names"][0] == "world"
    assert tuple(d["joint_names"].tolist()) == emb.joint_names
    xpos, _ = mj_fk(emb.model, qpos)
    np.testing.assert_allclose(d["body_pos_w"], xpos, atol=1e-6)


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_protomotions_is_wxyz(emb, tmp_path, suffix):
    motion = make_motion(emb, 30.0)
    out = export_motion(motion, emb, "protomotions", tmp_path / f"m{suffix}")
    t = np.arange(motion.num_frames) / 30.0
    pos, quat = root_at(t)
    dof = np.stack([joint_value(t, j) for j in range(emb.dof)], 1)
    if suffix == ".npz":
        d = load_plain(out)
        got_pos, got_quat, got_dof = d["base_frame_pos"], d["base_frame_wxyz"], d["joint_angles"]
        assert float(d["fps"]) == 30.0 and tuple(d["joint_names"].tolist()) == emb.joint_names
    else:
        with open(out, newline="") as f:
            rows = np.array([[float(v) for v in r] for r in csv.reader(f)])
        got_pos, got_quat, got_dof = rows[:, :3], rows[:, 3:7], rows[:, 7:]
    np.testing.assert_allclose(got_pos, pos, atol=1e-6)
    np.testing.assert_allclose(got_quat, quat, atol=1e-6)  # w first
    np.testing.assert_allclose(got_dof, dof, atol=1e-6)


def test_gmr_npz_is_xyzw_at_the_source_rate(emb, tmp_path):
    motion = make_motion(emb, 120.0)
    d = load_plain(export_motion(motion, emb, "gmr-npz", tmp_path / "m.npz"))
    assert float(d["fps"]) == 120.0 and d["root_pos"].shape == (motion.num_frames, 3)
    t = np.arange(motion.num_frames) / 120.0
    yaw = YAW_RATE * t
    np.testing.assert_allclose(d["root_rot"], np.stack([0 * t, 0 * t, np.sin(yaw / 2), np.cos(yaw / 2)], 1), atol=1e-6)
    np.testing.assert_allclose(d["dof_pos"][:, 5], joint_value(t, 5), atol=1e-6)
    assert tuple(d["joint_names"].tolist()) == emb.joint_names
    assert d["link_body_list"].tolist() == body_names(emb.model)[1:]
    assert d["local_body_pos"].shape == (motion.num_frames, emb.model.nbody - 1, 3)


def test_quaternions_stay_continuous_through_full_turns(emb):
    from br_sdk.formats import reference_track

    motion = make_motion(emb, 30.0)
    t = np.arange(motion.num_frames) / 30.0
    yaw = 5.0 * t  # 10 rad: w changes sign twice
    motion.root_quat = np.stack([np.cos(yaw / 2), 0 * t, 0 * t, np.sin(yaw / 2)], axis=1).astype(np.float32)
    motion.root_quat[::7] *= -1  # the same rotations with the other sign on some frames
    track = reference_track(motion, emb, 50.0)
    assert (np.einsum("ti,ti->t", track.root_quat[1:], track.root_quat[:-1]) > 0).all()
    assert (np.einsum("tbi,tbi->tb", track.body_quat[1:], track.body_quat[:-1]) > 0).all()
    np.testing.assert_allclose(track.root_ang_vel[:, 2], 5.0, atol=1e-3)  # slerp took the short way every time


def test_so3_derivative_of_a_constant_rate_rotation():
    from scipy.spatial.transform import Rotation

    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    t = np.arange(20) / 50.0
    q = Rotation.from_rotvec(1.3 * t[:, None] * axis).as_quat(scalar_first=True)
    np.testing.assert_allclose(so3_derivative(q, 1 / 50.0), np.tile(1.3 * axis, (20, 1)), atol=1e-9)


def test_formats_list_matches_the_cli():
    from br_sdk.cli.format_commands import FORMAT_NAMES

    assert tuple(FORMATS) == FORMAT_NAMES


# ------------------------------------------------------------------------------------------------------- CLI
def test_cli_convert_json(emb, tmp_path, capsys):
    from br_sdk.cli import main

    src = make_motion(emb, 30.0).save(tmp_path / "robot.npz")
    assert main(["convert", str(src), "--to", "mjlab-npz", "--out", str(tmp_path / "o.npz"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["frames"] == 101 and doc["fps"] == 50 and doc["quaternion"] == "wxyz"
    assert doc["joint_names"] == list(emb.joint_names)
    assert doc["body_names"] == np.load(tmp_path / "o.npz")["body_names"].tolist() and len(doc["body_names"]) == 30
    assert doc["body_order"] == "depth-first"


@pytest.mark.parametrize("extra, needle", [
    (["--to", "bvh", "--out", "o.npz"], "unknown format 'bvh'"),
    (["--to", "csv", "--out", "o.npz"], "csv is written as .csv"),
    (["--to", "csv", "--out", "o.csv", "--robot", "mini_humanoid"], "is for 'unitree_g1', not 'mini_humanoid'"),
    (["--to", "csv", "--out", "o.csv", "--robot", "no_such_robot"], "unknown robot 'no_such_robot'"),
    (["--to", "csv", "--out", "o.csv", "--fps", "0"], "fps must be positive"),
    (["--to", "mjlab-npz", "--out", "o.npz", "--bodies", "pelvis,no_link,torso_link"], "has no body 'no_link'"),
    (["--to", "mjlab-npz", "--out", "o.npz", "--bodies", "pelvis,pelvis"], "'pelvis' is listed twice"),
    (["--to", "holosoma-npz", "--out", "o.npz", "--bodies", "pelvis"], "matches bodies by name"),
    (["--to", "csv", "--out", "o.csv", "--exact-velocities"], "applies to holosoma-npz only"),
    (["--to", "gmr", "--out", "o.npz"], "gmr is written as .pkl"),
])
def test_cli_convert_errors_are_one_line(emb, tmp_path, capsys, monkeypatch, mini_spec, extra, needle):
    import br_sdk
    from br_sdk.cli import main

    monkeypatch.chdir(tmp_path)
    src = make_motion(emb, 30.0).save(tmp_path / "robot.npz")
    if "mini_humanoid" in extra:
        br_sdk.register_robot(mini_spec)
    assert main(["convert", str(src), *extra]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not list(tmp_path.glob("o.*"))


@pytest.mark.parametrize("kwargs, argv, field, flag", [
    ({"fmt": "bvh", "path": "o.npz"}, ["--to", "bvh", "--out", "o.npz"], "fmt", "--to"),
    ({"fmt": "csv", "path": "o.npz"}, ["--to", "csv", "--out", "o.npz"], "path", "--out"),
    ({"fmt": "csv", "path": "o.csv", "fps": 0.0}, ["--to", "csv", "--out", "o.csv", "--fps", "0"], "fps", "--fps"),
    ({"fmt": "mjlab-npz", "path": "o.npz", "bodies": "pelvis,pelvis"},
     ["--to", "mjlab-npz", "--out", "o.npz", "--bodies", "pelvis,pelvis"], "bodies", "--bodies"),
])
def test_export_errors_name_the_parameter_and_convert_names_the_flag(emb, tmp_path, capsys, monkeypatch, kwargs,
                                                                      argv, field, flag):
    """The library's error names export_motion's parameter; `br-sdk convert` prints the same error with its flag."""
    from br_sdk.cli import main
    from br_sdk.core.errors import BrSdkError

    monkeypatch.chdir(tmp_path)
    src = make_motion(emb, 30.0).save(tmp_path / "robot.npz")
    with pytest.raises(BrSdkError) as e:
        export_motion(src, None, **kwargs)
    assert e.value.field == field and not str(e.value).startswith("--")
    assert main(["convert", str(src), *argv]) == 2
    head = ": ".join(p for p in (e.value.file, flag) if p)
    expected = f"error: {head}: {e.value.problem}" + (f" (fix: {e.value.fix})" if e.value.fix else "")
    assert capsys.readouterr().err == " ".join(expected.split()) + "\n"


# --------------------------------------------------------------------------------- bodies of positional trackers
def urdf_tree(path) -> tuple[str, dict[str, list[str]], set[str]]:
    """(root link, children per link with fixed-joint links merged into their parent, links a joint moves) of a URDF,
    read with ElementTree."""
    import xml.etree.ElementTree as ET

    joints = [(j.find("parent").get("link"), j.find("child").get("link"), j.get("type"))
              for j in ET.parse(path).getroot().findall("joint")]
    parent = {c: (p, t) for p, c, t in joints}
    links = {p for p, _, _ in joints} | {c for _, c, _ in joints}
    root = next(iter(links - set(parent)))
    moving = {c for _, c, t in joints if t != "fixed"} | {root}

    def articulated_parent(link: str) -> str:
        p = parent[link][0]
        while p not in moving:
            p = parent[p][0]
        return p

    children: dict[str, list[str]] = {b: [] for b in moving}
    for b in moving - {root}:
        children[articulated_parent(b)].append(b)
    return root, children, moving


@pytest.fixture
def mini_welded(tmp_path):
    """The mini humanoid with its left wrist welded by the spec (joints.exclude): the description still moves it."""
    from minirobot import spec_dict, write_robot

    import br_sdk

    spec = spec_dict()
    spec["joints"] = {"exclude": ["left_wrist"]}
    path = write_robot(tmp_path / "mini", spec=spec)
    br_sdk.register_robot(path)
    return br_sdk.get_robot("mini_humanoid"), tmp_path / "mini" / "mini.urdf"


def test_articulated_bodies_breadth_first_by_name_from_the_urdf(mini_welded):
    from br_sdk.formats import bodies as B

    emb, urdf = mini_welded
    root, children, moving = urdf_tree(urdf)
    assert "left_wrist_link" in moving and "left_hand" not in moving  # welded by us, moved by the description
    got = B.body_names(emb, B.articulated_order(emb, "breadth-first"))
    want, queue = [], [root]
    while queue:
        b = queue.pop(0)
        want.append(b)
        queue.extend(sorted(children[b]))
    assert got == want
    depth = B.body_names(emb, B.articulated_order(emb, "depth-first"))
    assert sorted(depth) == sorted(moving) and depth[0] == root
    for b in depth[1:]:  # depth-first: every body comes after its articulated parent
        parent = next(p for p, c in children.items() if b in c)
        assert depth.index(parent) < depth.index(b)


def test_positional_formats_refuse_a_robot_the_framework_lacks_unless_given_bodies(mini_welded, tmp_path):
    from br_sdk.core.errors import BrSdkError

    emb, _ = mini_welded
    motion = make_motion(emb, 30.0)
    with pytest.raises(BrSdkError, match="ships no mini_humanoid robot"):
        export_motion(motion, emb, "mjlab-npz", tmp_path / "m.npz")
    assert not (tmp_path / "m.npz").exists()
    d = load_plain(export_motion(motion, emb, "beyondmimic-npz", tmp_path / "a.npz", bodies="articulated"))
    from br_sdk.formats import bodies as B

    assert d["body_names"].tolist() == B.body_names(emb, B.articulated_order(emb, "breadth-first"))

    # a framework's own list from a file (text with comments, or YAML), in its order; fixed links allowed
    order = ["torso", "left_hand", "pelvis", "right_foot"]
    (tmp_path / "bodies.txt").write_text("# my robot config\ntorso, left_hand\npelvis\n  right_foot  # foot\n")
    (tmp_path / "bodies.yaml").write_text("[" + ", ".join(order) + "]\n")
    qpos = by_hand_qpos(motion, 50.0)
    xpos, _ = mj_fk(emb.model, qpos)
    rows = [body_names(emb.model).index(n) for n in order]
    for f in ("bodies.txt", "bodies.yaml"):
        d = load_plain(export_motion(motion, emb, "mjlab-npz", tmp_path / "b.npz", bodies=str(tmp_path / f)))
        assert d["body_names"].tolist() == order
        np.testing.assert_allclose(d["body_pos_w"], xpos[:, rows], atol=1e-6)
    (tmp_path / "bad.yaml").write_text("pelvis: 1\n")
    with pytest.raises(BrSdkError, match="not a list of body names"):
        export_motion(motion, emb, "mjlab-npz", tmp_path / "c.npz", bodies=str(tmp_path / "bad.yaml"))
    with pytest.raises(BrSdkError, match="has no body 'world'"):
        export_motion(motion, emb, "mjlab-npz", tmp_path / "c.npz", bodies="world,pelvis")
    d = load_plain(export_motion(motion, emb, "mjlab-npz", tmp_path / "l.npz", bodies=order))  # a Python list
    assert d["body_names"].tolist() == order


@pytest.mark.parametrize("robot", br_sdk.list_robots())
def test_every_builtin_robot_exports_to_every_format(robot, tmp_path):
    """Name-matched and generic formats for any robot; the positional ones for the robots their framework ships,
    and for the others with --bodies articulated (then every row is its body's FK pose) or refused."""
    from br_sdk.core.errors import BrSdkError
    from br_sdk.formats import bodies as B

    emb = robot_or_skip(robot)
    motion = make_motion(emb, 30.0)
    for name, spec in FORMATS.items():
        out = tmp_path / f"{name}{spec.suffixes[0]}"
        if spec.robots is not None and robot not in spec.robots:
            with pytest.raises(BrSdkError, match=f"ships no {robot} robot"):
                export_motion(motion, emb, name, out)
            d = load_plain(export_motion(motion, emb, name, out, bodies="articulated"))
        elif spec.suffixes[0] == ".pkl":
            export_motion(motion, emb, name, out)
            continue
        else:
            export_motion(motion, emb, name, out)
            if spec.bodies not in B.ORDERS:
                continue
            d = load_plain(out)
        names = d["body_names"].tolist()
        assert len(names) == len(B.moving_bodies(emb))
        xpos, _ = mj_fk(emb.model, by_hand_qpos(motion, 50.0))
        np.testing.assert_allclose(d["body_pos_w"], xpos[:, [body_names(emb.model).index(n) for n in names]],
                                   atol=1e-5)
