"""Streaming benchmark: accuracy of br_sdk.stream against offline decoding per lookahead, per-frame latency, and
video → robot frames/s end to end.

    python benchmarks/bench_stream.py [--robot unitree_g1] [--json]

Accuracy: MAMPJPE (mm, br_sdk.evaluate against the same clip's targets), jitter and the mean joint-angle difference
to offline decoding (Decoder.decode), for offline decoding and the stream at lookahead L = 0, 1, 2, 4, 7 (30 fps),
on the BVH clips in ../shared/motions/bvh (resampled to 30 fps) and on generated clips; the stream's clip
statistics are running medians (what a live stream has) and, for MAMPJPE, a calibration from the clip itself.
Latency: br_sdk.stream.bench (push → robot frame, warm).
Video: MediaPipe Pose + br_sdk.human.video.LiveKeypoints + stream push per frame on ../shared/videos, frames/s.
The numbers are noisy on a loaded machine: compare within one run.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import br_sdk
from br_sdk.human.generator import generate_clip
from br_sdk.retargeting.decoder import load_decoder
from br_sdk.stream import frames_to_motion
from br_sdk.stream import open as open_stream
from br_sdk.stream.bench import bench_stream

SHARED = Path(__file__).resolve().parents[2] / "shared"
LOOKAHEADS = (0, 1, 2, 4, 7)


def _stream(session, keypoints):
    out = []
    for kp in keypoints:
        out += session.push(kp)
    return out + session.flush()


def accuracy(robot: str) -> dict:
    emb = br_sdk.get_robot(robot)
    dec = load_decoder(emb.name, emb)
    clips = {p.stem: br_sdk.load_motion(p, fps=30) for p in sorted((SHARED / "motions" / "bvh").glob("*.bvh"))}
    for kind, seed in (("walk_turn", 11), ("arm_circles", 12), ("squat", 13)):
        clips[f"gen_{kind}"] = generate_clip(kind, seed=seed, duration=8.0)
    rows = {}
    for name, m in clips.items():
        off = dec.decode(m)
        ev = br_sdk.evaluate(off, m, emb)
        row = {"frames": m.num_frames, "offline": ev["mampjpe_mm"], "offline_jitter": ev["jitter_10m_s3"]}
        for L in LOOKAHEADS:
            for tag, cal in (("running", None), ("calibrated", m.keypoints)):
                fr = _stream(open_stream(emb, fps=m.fps, lookahead=L, decoder=dec, calibration=cal), m.keypoints)
                rm = frames_to_motion(fr, emb, m.fps)
                ev = br_sdk.evaluate(rm, m, emb)
                row[f"L{L}_{tag}"] = ev["mampjpe_mm"]
                if tag == "running":
                    row[f"L{L}_jitter"] = ev["jitter_10m_s3"]
                    row[f"L{L}_dq_deg"] = float(np.degrees(np.abs(rm.dof_pos - off.dof_pos).mean()))
        rows[name] = row
        print(name, {k: round(v, 2) for k, v in row.items()}, file=sys.stderr)
    return rows


def video_fps(robot: str, max_frames: int = 90) -> dict:
    """MediaPipe Pose + br_sdk.human.video.LiveKeypoints + stream push, frame by frame (as `br-sdk stream --live`)."""
    import importlib.util

    if importlib.util.find_spec("mediapipe") is None:
        return {}
    from br_sdk.human.video import LiveKeypoints, VideoPose

    emb = br_sdk.get_robot(robot)
    out = {}
    for path in sorted((SHARED / "videos").glob("*.mp4")):
        vp = VideoPose(path)
        live = LiveKeypoints(vp.fps, vp.width, vp.height)
        s = open_stream(emb, fps=vp.fps, lookahead=4)
        n = 0
        t_pose = 0.0
        t0 = last = time.perf_counter()
        for _, w, im in vp.landmarks(max_frames):
            t_pose += time.perf_counter() - last
            n += 1
            kp = live(w, im)
            if kp is not None:
                s.push(kp)
            last = time.perf_counter()
        s.flush()
        wall = time.perf_counter() - t0
        vp.close()
        out[path.name] = {"frames": n, "pushed": s.frames_in, "frames_per_s": n / wall,
                          "pose_ms_per_frame": 1e3 * t_pose / max(n, 1), "size": [vp.width, vp.height]}
        print(path.name, out[path.name], file=sys.stderr)
    return out


BONES = [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (1, 6), (6, 7), (7, 8), (8, 9), (0, 10), (10, 11), (11, 12),
         (12, 13), (0, 14), (14, 15), (15, 16), (16, 17)]


def picture(out: Path, robot: str, video: str = "pose2sim_cam01.mp4", frame: int = 50) -> Path:
    """The 18 keypoints (image landmarks mapped as br_sdk.human.video.MAPPING does) over a video frame, and the robot
    retargeted from the whole clip (decoder + refine) at that frame beside it."""
    import cv2
    import mujoco

    from br_sdk.human.video import MAPPING, TORSO_FRACTION, VideoPose, load_video

    path = SHARED / "videos" / video
    emb = br_sdk.get_robot(robot)
    m = load_video(path)
    rm = br_sdk.retarget(m, emb, refine=True)
    vp = VideoPose(path)
    for i, _, im in vp.landmarks(frame + 1):
        if i == frame:
            img, lm = vp.last_image.copy(), im
    vp.close()
    h, w = img.shape[:2]
    px = lm * [w, h]
    pts = np.empty((18, 2))
    for k, (name, (idx, _)) in enumerate(MAPPING.items()):
        if name == "torso":
            hips, sh = px[[23, 24]].mean(0), px[[11, 12]].mean(0)
            pts[k] = hips + TORSO_FRACTION * (sh - hips)
        else:
            pts[k] = px[list(idx)].mean(0)
    for a, b in BONES:
        cv2.line(img, tuple(int(v) for v in pts[a]), tuple(int(v) for v in pts[b]), (40, 220, 255), 6, cv2.LINE_AA)
    for p in pts:
        cv2.circle(img, tuple(int(v) for v in p), 11, (30, 30, 230), -1, cv2.LINE_AA)
    scale = 480 / h
    img = cv2.resize(img, (round(w * scale), 480), interpolation=cv2.INTER_AREA)
    model = emb.model
    rw, rh = 360, 480
    model.vis.global_.offwidth, model.vis.global_.offheight = max(model.vis.global_.offwidth, rw), max(
        model.vis.global_.offheight, rh)
    renderer = mujoco.Renderer(model, rh, rw)
    data = mujoco.MjData(model)
    t = frame - m.meta["first_frame"]
    data.qpos[:] = rm.qpos()[t]
    mujoco.mj_forward(model, data)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = 2.6, 180.0, -8.0  # looking along +x at the robot's front
    cam.lookat[:] = [data.qpos[0], data.qpos[1], 0.65]
    renderer.update_scene(data, camera=cam)
    robot_img = cv2.cvtColor(renderer.render(), cv2.COLOR_RGB2BGR)
    both = np.hstack([img, robot_img])
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), both, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="unitree_g1")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--skip-accuracy", action="store_true")
    ap.add_argument("--skip-video", action="store_true")
    ap.add_argument("--picture", type=Path, default=None, help="only write the README picture (PNG) here")
    args = ap.parse_args()
    if args.picture:
        print(picture(args.picture, args.robot))
        return 0
    doc = {"latency": bench_stream(args.robot)}
    print("latency", json.dumps(doc["latency"]), file=sys.stderr)
    if not args.skip_accuracy:
        doc["accuracy_mampjpe_mm"] = accuracy(args.robot)
    if not args.skip_video:
        doc["video"] = video_fps(args.robot)
    if args.json:
        json.dump(doc, sys.stdout, indent=2, default=float)
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
