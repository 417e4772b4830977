"""The SDK's mjlab-npz export read by mjlab's own code (its venv: ``BR_SDK_MJLAB_PYTHON``, from
``.ci/venv_mjlab.sh``; mjlab pins mujoco 3.11, the SDK needs 4): ``unitree_g1_flat_tracking_env_cfg()`` (tracked
bodies, anchor), ``Entity(get_g1_robot_cfg()).find_bodies(..., preserve_order=True)`` (its body indexes),
``MotionLoader`` (the file read through them), and FK of mjlab's own G1 model at the file's joint positions. Not
exercised: the simulation pass of ``csv_to_npz.py`` (its ``MotionLoader``, the resampling, is run), and
``MotionCommand`` itself (it needs a ``ManagerBasedRlEnv``: a mujoco-warp simulation), which adds the
env origin to the positions it got from the loader. Skipped with a reason without that venv; ``slow`` (mjlab's
imports and its per-frame slerp take about a minute): run with ``-m slow``."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from trackerdata import ANCHOR, G1_TRACKED, assert_poses, coincident, make_g1_motions, source_fk

from br_sdk.formats import export_motion

MJLAB_READ = r'''
import sys
import mujoco
import numpy as np
import torch
from mjlab.asset_zoo.robots.unitree_g1.g1_constants import get_g1_robot_cfg
from mjlab.entity import Entity
from mjlab.tasks.tracking.config.g1.env_cfgs import unitree_g1_flat_tracking_env_cfg
from mjlab.tasks.tracking.mdp.commands import MotionLoader
from mjlab.scripts.csv_to_npz import MotionLoader as CsvLoader

cmd = unitree_g1_flat_tracking_env_cfg().commands["motion"]
robot = Entity(get_g1_robot_cfg())
idx = torch.tensor(robot.find_bodies(cmd.body_names, preserve_order=True)[0], dtype=torch.long)
model = robot.spec.compile()
data = mujoco.MjData(model)
jadr = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in robot.joint_names]
bids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in cmd.body_names]
for motion_file in sys.argv[1:]:
    m = MotionLoader(motion_file, idx, device="cpu")
    root = robot.body_names.index("pelvis")
    raw = np.load(motion_file)
    fk_pos, fk_quat = [], []
    for t in range(m.time_step_total):  # mjlab's own G1 model at the file's root pose and joint positions
        data.qpos[:3] = raw["body_pos_w"][t, root]
        data.qpos[3:7] = raw["body_quat_w"][t, root]
        data.qpos[jadr] = m.joint_pos[t].numpy()
        mujoco.mj_kinematics(model, data)
        fk_pos.append(data.xpos[bids].copy())
        fk_quat.append(data.xquat[bids].copy())
    csv = CsvLoader(motion_file[:-4] + ".csv", input_fps=30, output_fps=50, device="cpu")  # its resampling
    np.savez(motion_file[:-4] + "_read.npz", body_pos_w=m.body_pos_w.numpy(), body_quat_w=m.body_quat_w.numpy(),
             csv_root_pos=csv.motion_base_poss.numpy(), csv_root_quat=csv.motion_base_rots.numpy(),
             csv_dof_pos=csv.motion_dof_poss.numpy(),
             joint_pos=m.joint_pos.numpy(), names=np.array(cmd.body_names), anchor=cmd.anchor_body_name,
             anchor_index=cmd.body_names.index(cmd.anchor_body_name), joint_names=np.array(robot.joint_names),
             mjlab_fk_pos=np.array(fk_pos), mjlab_fk_quat=np.array(fk_quat), mujoco=mujoco.__version__)
'''


@pytest.fixture(scope="module")
def mjlab_read(tmp_path_factory):
    """Both motions exported as mjlab-npz and read by mjlab's own code in its venv (one subprocess)."""
    py = os.environ.get("BR_SDK_MJLAB_PYTHON")
    if not py or not Path(py).is_file():
        pytest.skip("BR_SDK_MJLAB_PYTHON is not set to a python with mjlab (build one with .ci/venv_mjlab.sh)")
    motions, emb = make_g1_motions(tmp_path_factory.mktemp("home"))
    out = tmp_path_factory.mktemp("mjlab")
    files = {n: export_motion(m, emb, "mjlab-npz", out / f"{n}.npz") for n, m in motions.items()}
    for n, m in motions.items():  # the CSV that mjlab's csv_to_npz.py reads, at the source rate (30 fps)
        export_motion(m, emb, "csv", out / f"{n}.csv")
    script = out / "read.py"
    script.write_text(MJLAB_READ)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    res = subprocess.run([py, str(script), *map(str, files.values())], capture_output=True, text=True, env=env,
                         timeout=600, cwd=out)
    assert res.returncode == 0, res.stderr[-3000:]
    return {n: np.load(str(f)[:-4] + "_read.npz") for n, f in files.items()}, motions, emb


@pytest.mark.slow
@pytest.mark.parametrize("name", ["squat", "turn"])
def test_mjlab_motion_loader_reads_the_tracked_bodies(mjlab_read, name):
    read, motions, emb = mjlab_read
    r, motion = read[name], motions[name]
    names = tuple(r["names"].tolist())
    assert names == G1_TRACKED and str(r["anchor"]) == ANCHOR and r["mujoco"].item().startswith("3.")
    assert tuple(r["joint_names"].tolist()) == emb.joint_names  # mjlab's G1 joint order is ours
    rows, src = coincident(motion)
    ref_pos, ref_quat = source_fk(emb, motion, names)
    assert_poses(r["body_pos_w"][rows], r["body_quat_w"][rows], ref_pos[src], ref_quat[src], names, f"mjlab {name}")
    a = int(r["anchor_index"])
    assert_poses(r["body_pos_w"][rows][:, a:a + 1], r["body_quat_w"][rows][:, a:a + 1], ref_pos[src][:, a:a + 1],
                 ref_quat[src][:, a:a + 1], [ANCHOR], f"mjlab {name} anchor")
    # the file's 50 Hz frames are those mjlab's csv_to_npz.py makes of our CSV (its MotionLoader's resampling), to
    # its float32 arithmetic: joints and root position to a few float32 steps, the root orientation to 0.1° (its
    # float32 slerp of nearly equal quaternions: acos near 1; ours are float64 slerps, then stored as float32)
    assert len(r["csv_dof_pos"]) == len(r["joint_pos"])
    np.testing.assert_allclose(r["joint_pos"], r["csv_dof_pos"], atol=2e-6)
    root = names.index("pelvis")
    np.testing.assert_allclose(r["body_pos_w"][:, root], r["csv_root_pos"], atol=2e-6)
    assert_poses(r["body_pos_w"][:, root:root + 1], r["body_quat_w"][:, root:root + 1], r["csv_root_pos"][:, None],
                 r["csv_root_quat"][:, None], ["pelvis"], f"mjlab csv_to_npz {name}")
    # mjlab's own G1 model puts the same bodies where the file says (its frames are the description's)
    assert_poses(r["body_pos_w"], r["body_quat_w"], r["mjlab_fk_pos"], r["mjlab_fk_quat"], names,
                 f"mjlab model FK {name}")


def test_mjlab_venv_script_is_executable():
    script = Path(__file__).resolve().parents[1] / ".ci" / "venv_mjlab.sh"
    assert script.is_file() and os.access(script, os.X_OK)
