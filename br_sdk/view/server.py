"""The viewer's server (``br-sdk view``): viser serves the scene and the controls to a browser, on 127.0.0.1 unless
told otherwise.

Scene: the robot's meshes (one node per body, :func:`br_sdk.view.scene.robot_meshes`, sent once per robot and kept
while other robots are shown), the human's 18 keypoints and bones beside it (orange, :func:`beside`) and the
robot-proportioned targets overlaid on it (cyan points), the executed motion as a translucent ghost when there is one,
a ground grid. Controls: the timeline (play / pause, the frame slider, speed), the traces under it with the current
frame marked by a red line (:mod:`br_sdk.view.traces`), what to show, a button that runs the feasibility check and
the closed-loop execution (:func:`br_sdk.evaluation.playback.physics_check`'s stages) for the residual trace and the
ghost; for a folder run the clip list (:mod:`br_sdk.view.manifest`), failures first, with a failures-only filter.
"""
from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from br_sdk.core.errors import BrSdkError, require_module
from br_sdk.core.keypoints import PARENTS
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.evaluation.render import GHOST_RGBA, HUMAN_RGBA, beside, camera_right
from br_sdk.human.loader import load_motion
from br_sdk.physics.feasibility import feasibility
from br_sdk.physics.tracker import execute as tracker_execute
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_robot
from br_sdk.robots.registry import resolve_robot
from br_sdk.view.manifest import ClipEntry, ViewerError, read_manifest, sort_clips
from br_sdk.view.scene import body_poses, kinematics, robot_meshes
from br_sdk.view.timeline import SPEEDS, Timeline
from br_sdk.view.traces import Trace, traces

GAP_M = 0.9
"""Horizontal distance (m) from the robot's root to the human's pelvis when drawn beside it."""
TRACE_HZ = 4.0
"""While playing, the traces' current-frame marks are redrawn at most this often (the scene at every frame)."""
BONES = np.array([(p, j) for j, p in enumerate(PARENTS) if p >= 0])
"""[17, 2] keypoint index pairs (parent, child) drawn as bones."""
TARGET_RGB = (0, 190, 230)


@dataclass
class ClipView:
    """Everything the viewer shows of one clip, computed once when it is opened (:func:`prepare`).

    Attributes:
        emb: the robot; motion: the robot motion; human: the human motion on the robot's frames, or None.
        pos, quat: float32 [T, B, 3] / [T, B, 4] body poses of the robot's drawn bodies.
        ghost_pos, ghost_quat: the same for the executed motion, or None.
        human_kp: float64 [T, 18, 3] the human beside the robot, or None; targets: [T, 18, 3] or None.
        traces: the plots; title: a label; note: what is missing and why ("" when nothing).
    """

    emb: Embodiment
    motion: RobotMotion
    human: HumanMotion | None
    pos: np.ndarray
    quat: np.ndarray
    ghost_pos: np.ndarray | None
    ghost_quat: np.ndarray | None
    human_kp: np.ndarray | None
    targets: np.ndarray | None
    traces: list[Trace]
    title: str
    note: str = ""

    @property
    def frames(self) -> int:
        return self.motion.num_frames


def on_robot_frames(human: HumanMotion, rm: RobotMotion) -> HumanMotion:
    """The human motion at the robot motion's frame times (nearest frame; the same motion when the frames already
    match)."""
    if human.num_frames == rm.num_frames and abs(human.fps - rm.fps) < 1e-6:
        return human
    idx = np.clip(np.round(np.arange(rm.num_frames) * human.fps / rm.fps).astype(int), 0, human.num_frames - 1)
    return HumanMotion(human.keypoints[idx], rm.fps, name=human.name, meta=human.meta,
                       contacts=None if human.contacts is None else human.contacts[idx])


def _executed_qpos(executed: RobotMotion | np.ndarray, emb: Embodiment, frames: int) -> np.ndarray:
    if isinstance(executed, RobotMotion):
        check_robot(executed, emb)
        q = executed.qpos()
    else:
        q = np.asarray(executed, np.float64)
    if q.ndim != 2 or q.shape[1] != emb.model.nq or not len(q):
        raise ViewerError(f"executed states have shape {list(q.shape)}, not [k ≥ 1, {emb.model.nq}]",
                          field="executed", fix="a robot motion of the same robot")
    return q[np.minimum(np.arange(frames), len(q) - 1)]  # after a failure the robot stays where it ended


def prepare(motion: RobotMotion, emb: Embodiment | str | None = None, human: HumanMotion | None = None, *,
            executed: RobotMotion | np.ndarray | None = None, residual: np.ndarray | None = None,
            title: str = "", gap: float = GAP_M) -> ClipView:
    """Compute what the viewer shows of a clip (poses, the human beside, targets, traces).

    Args:
        motion: the robot motion; emb: its robot (default ``motion.robot``).
        human: the human motion it came from (resampled to the robot's frames when its rate differs), or None.
        executed: the executed motion (a robot motion, or qpos rows [k, 7 + d] at the motion's frame times), or None.
        residual: [T] feasibility residual force ÷ m·g, or None.
        gap: m, the human's distance from the robot.
    """
    emb = resolve_robot(emb or motion.robot)
    check_robot(motion, emb)
    bodies = np.asarray(robot_meshes(emb).bodies, int)
    kin = kinematics(motion.qpos(), emb)  # MuJoCo's FK, once: body poses, keypoints and soles
    pos, quat = kin.xpos[:, bodies].astype(np.float32), kin.xquat[:, bodies].astype(np.float32)
    gpos = gquat = None
    if executed is not None:
        gpos, gquat = body_poses(_executed_qpos(executed, emb, motion.num_frames), emb, tuple(bodies))
    kp = tg = None
    if human is not None:
        human = on_robot_frames(human, motion)
        kp = beside(human.keypoints, motion.root_pos, gap * camera_right())
        tg = emb.targets(human.keypoints).astype(np.float64)
    plots = traces(motion, emb, human, residual=residual, keypoints=kin.points(emb.model, emb.keypoint_points()),
                   soles=kin.points(emb.model, emb.sole_points()))
    return ClipView(emb=emb, motion=motion, human=human, pos=pos, quat=quat, ghost_pos=gpos, ghost_quat=gquat,
                    human_kp=kp, targets=tg, traces=plots,
                    title=title or motion.robot, note="" if human is not None else "no human motion")


def require_viser():
    """The ``viser`` module, or a :class:`ViewerError` naming the extra that installs it."""
    return require_module("viser", ViewerError("the viewer needs viser", field="view",
                                               fix='pip install "br-sdk[view]"'))


class _RobotNodes:
    """The viser nodes of one robot (solid or ghost): a frame per body, its geoms as children."""

    def __init__(self, server, emb: Embodiment, root: str, ghost: bool) -> None:
        meshes = robot_meshes(emb)
        self.bodies = {b: server.scene.add_frame(f"{root}/b{b}", show_axes=False) for b in meshes.bodies}
        for k, g in enumerate(meshes.geoms):
            rgb = tuple(int(255 * c) for c in GHOST_RGBA[:3]) if ghost else g.rgb
            server.scene.add_mesh_simple(f"{root}/b{g.body}/g{k}", g.vertices, g.faces, color=rgb,
                                         opacity=GHOST_RGBA[3] if ghost else (g.opacity if g.opacity < 1 else None),
                                         cast_shadow=not ghost, receive_shadow=not ghost)
        self.root = server.scene.add_frame(root, show_axes=False)
        self.order = meshes.bodies

    def pose(self, pos: np.ndarray, quat: np.ndarray) -> None:
        for k, b in enumerate(self.order):
            h = self.bodies[b]
            h.position = pos[k]
            h.wxyz = quat[k]

    def show(self, visible: bool) -> None:
        self.root.visible = visible


class Viewer:
    """A running viewer: a viser server with the scene and the controls.

    Args:
        host: interface to serve on (default loopback only); port: TCP port (0: a free one).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8080) -> None:
        viser = require_viser()

        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.url = f"http://{host}:{self.server.get_port()}"
        self.timeline = Timeline()
        self.clip: ClipView | None = None
        self.shown_frame = -1
        self._robots: dict[tuple[str, str, bool], _RobotNodes] = {}
        self._cache: OrderedDict[int, ClipView] = OrderedDict()
        self._lock = threading.RLock()
        self._entries: list[ClipEntry] = []
        self._labels: dict[str, ClipEntry] = {}
        self._trace_handles: list = []
        self._trace_span: list[tuple[float, float]] = []
        self._trace_t = 0.0
        s = self.server
        s.scene.set_up_direction("+z")
        s.scene.add_grid("/grid", width=40.0, height=40.0, cell_size=0.5, section_size=1.0,
                         shadow_opacity=0.2, plane_color=(235, 235, 235), plane_opacity=1.0, position=(0, 0, -0.001))
        self._human_pts = s.scene.add_point_cloud("/human/joints", np.zeros((18, 3), np.float32),
                                                  tuple(int(255 * c) for c in HUMAN_RGBA[:3]), point_size=0.05,
                                                  point_shape="circle", visible=False)
        self._human_bones = s.scene.add_line_segments("/human/bones", np.zeros((len(BONES), 2, 3), np.float32),
                                                      tuple(int(255 * c) for c in HUMAN_RGBA[:3]), thickness=0.025,
                                                      visible=False)
        self._targets = s.scene.add_point_cloud("/targets", np.zeros((18, 3), np.float32), TARGET_RGB,
                                                point_size=0.035, point_shape="circle", visible=False)
        gui = s.gui
        self._clips_folder = None  # made by open_folder, above the timeline
        with gui.add_folder("Timeline"):
            self._play = gui.add_button("Play")
            self._slider = gui.add_slider("frame", min=0, max=1, step=1, initial_value=0)
            self._speed = gui.add_dropdown("speed", tuple(f"{v:g}×" for v in SPEEDS), initial_value="1×")
            self._time = gui.add_markdown("")
        self._traces_folder = gui.add_folder("Traces")
        with gui.add_folder("Show"):
            self._show_robot = gui.add_checkbox("robot", True)
            self._show_human = gui.add_checkbox("human beside", True)
            self._show_targets = gui.add_checkbox("targets on the robot", True)
            self._show_ghost = gui.add_checkbox("executed (ghost)", True)
            self._follow = gui.add_checkbox("camera follows", True)
            self._physics = gui.add_button("feasibility + execution")
            self._status = gui.add_markdown("")
        self._play.on_click(lambda _: self.toggle_play())
        self._slider.on_update(self._on_slider)
        self._speed.on_update(lambda _: self.timeline.set_speed(float(self._speed.value.rstrip("×"))))
        for box in (self._show_robot, self._show_human, self._show_targets, self._show_ghost):
            box.on_update(lambda _: self._draw(self.timeline.frame(), force=True))
        self._physics.on_click(lambda _: threading.Thread(target=self.run_physics, daemon=True).start())
        s.on_client_connect(self._on_connect)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="br-sdk-view", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------------------------------ clips
    def show(self, clip: ClipView, frame: int = 0) -> None:
        """Show a clip from ``frame`` (paused)."""
        with self._lock:
            key_of = (clip.emb.name, clip.emb.spec_sha256)
            for key, nodes in self._robots.items():
                if key[:2] != key_of:
                    nodes.show(False)
            solid = self._nodes(clip.emb, ghost=False)
            solid.show(True)
            ghost = self._nodes(clip.emb, ghost=True) if clip.ghost_pos is not None else None
            if ghost is not None:
                ghost.show(self._show_ghost.value)
            elif (*key_of, True) in self._robots:
                self._robots[(*key_of, True)].show(False)
            self.clip = clip
            self.timeline.reset(clip.frames, clip.motion.fps)
            self._slider.max = max(1, clip.frames - 1)
            self._build_traces(clip)
            self.shown_frame = -1
            self.set_frame(frame)
            self._status.content = clip.note and f"_{clip.note}_"

    def _nodes(self, emb: Embodiment, ghost: bool) -> _RobotNodes:
        key = (emb.name, emb.spec_sha256, ghost)
        if key not in self._robots:  # meshes go to the browser once per robot and stay (hidden when not shown)
            self._robots[key] = _RobotNodes(self.server, emb, f"/{'ghost' if ghost else 'robot'}/{emb.name}", ghost)
        return self._robots[key]

    def open_folder(self, path: str | Path, *, show_first: bool = True) -> int:
        """List a folder run's clips (its ``manifest.jsonl``) and show the first of the sorted list; returns the
        number of clips."""
        entries, bad = read_manifest(path)
        self._entries = entries
        self._skipped_lines = bad
        if self._clips_folder is None:
            gui = self.server.gui
            self._clips_folder = gui.add_folder("Clips", order=-1.0)
            with self._clips_folder:
                self._failures_only = gui.add_checkbox("failures only", False)
                self._clip_summary = gui.add_markdown("")
                self._clip_list = gui.add_dropdown("clip", ("",))
                self._clip_info = gui.add_markdown("")
            self._clip_list.on_update(self._on_pick)
            self._failures_only.on_update(lambda _: self._fill_list())
        self._fill_list(show=show_first)
        return len(entries)

    def _fill_list(self, show: bool = True) -> None:
        shown = sort_clips(self._entries, failures_only=self._failures_only.value)
        self._labels = {e.label(): e for e in shown}
        options = tuple(self._labels) or ("(no clips)",)
        self._clip_list.options = options
        n_fail = sum(e.failed for e in self._entries)
        skipped = f", {self._skipped_lines} unreadable line(s) skipped" if getattr(self, "_skipped_lines", 0) else ""
        self._clip_summary.content = (f"{len(self._entries)} clips, {n_fail} failed{skipped}; listed: failures first, "
                                      "then by MAMPJPE")
        if show and shown:
            self.pick(shown[0])

    def _on_pick(self, event) -> None:
        if event.client is None:  # set by pick() itself
            return
        e = self._labels.get(self._clip_list.value)
        if e is not None and (self.clip is None or self.clip.title != e.label()):
            self.pick(e)

    def pick(self, entry: ClipEntry) -> ClipView | None:
        """Open a clip of the list (prepared once, then kept among the last few); returns it, None when it cannot be
        read (the reason is shown)."""
        info = [f"**{entry.name}**: {entry.status}", f"MAMPJPE {entry.mampjpe_mm:.1f} mm" if entry.mampjpe_mm else "",
                {None: "", True: "executed to the end", False: "execution FAILED"}[entry.exec_ok]]
        if entry.error:
            info.append(f"error: {entry.error}")
        self._clip_info.content = " · ".join(i for i in info if i)
        if self._clip_list.value != entry.label() and entry.label() in self._labels:
            self._clip_list.value = entry.label()
        clip = self._cache.get(entry.index)
        if clip is None:
            try:
                clip = load_clip(entry)
            except BrSdkError as err:
                self._status.content = f"cannot show {entry.name}: {err.line()}"
                return None
            self._cache[entry.index] = clip
            while len(self._cache) > 8:
                self._cache.popitem(last=False)
        self.show(clip)
        return clip

    # --------------------------------------------------------------------------------------- timeline
    def toggle_play(self) -> None:
        if self.timeline.playing:
            self.set_frame(self.timeline.pause())
            self._play.label = "Play"
        else:
            self.timeline.play()
            self._play.label = "Pause"

    def _on_slider(self, event) -> None:
        if event.client is None:  # our own update while playing
            return
        self.set_frame(self.timeline.seek(int(self._slider.value)))

    def set_frame(self, frame: int) -> None:
        """Show ``frame`` (and keep playing from there when playing)."""
        self.timeline.seek(frame)
        self._draw(self.timeline.frame(), force=True)

    def _loop(self) -> None:
        while not self._stop.is_set():
            if self.timeline.playing and self.clip is not None:
                self._draw(self.timeline.frame())
            self._stop.wait(max(0.002, self.timeline.wait_s()))

    def _draw(self, i: int, force: bool = False) -> None:
        with self._lock:
            clip = self.clip
            if clip is None or (i == self.shown_frame and not force):
                return
            i = min(i, clip.frames - 1)
            with self.server.atomic():
                solid = self._robots[(clip.emb.name, clip.emb.spec_sha256, False)]
                solid.show(self._show_robot.value)
                solid.pose(clip.pos[i], clip.quat[i])
                gkey = (clip.emb.name, clip.emb.spec_sha256, True)
                if clip.ghost_pos is not None and gkey in self._robots:
                    self._robots[gkey].show(self._show_ghost.value)
                    self._robots[gkey].pose(clip.ghost_pos[i], clip.ghost_quat[i])
                human = clip.human_kp is not None and self._show_human.value
                self._human_pts.visible = self._human_bones.visible = human
                if human:
                    kp = clip.human_kp[i].astype(np.float32)
                    self._human_pts.points = kp
                    self._human_bones.points = kp[BONES]
                self._targets.visible = clip.targets is not None and self._show_targets.value
                if self._targets.visible:
                    self._targets.points = clip.targets[i].astype(np.float32)
                self._slider.value = i
                self._time.content = f"frame {i} / {clip.frames - 1} · {i / clip.motion.fps:.2f} s of " \
                                     f"{(clip.frames - 1) / clip.motion.fps:.2f} s"
                if self._follow.value:
                    for client in self.server.get_clients().values():
                        self._aim(client, i)
                now = time.monotonic()
                if force or not self.timeline.playing or now - self._trace_t >= 1.0 / TRACE_HZ:
                    self._mark_traces(i)
                    self._trace_t = now
            self.shown_frame = i

    # ----------------------------------------------------------------------------------------- camera
    def _look(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        clip = self.clip
        root = clip.motion.root_pos[min(i, clip.frames - 1)].astype(np.float64)
        h = 0.8 * float(clip.emb.nominal_qpos()[2])
        side = 0.5 * GAP_M * camera_right() if clip.human_kp is not None and self._show_human.value else 0.0
        look = np.array([root[0], root[1], h]) + side
        az, el, dist = np.radians(135.0), np.radians(-15.0), 3.6
        forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        return look, look - dist * forward

    def _aim(self, client, i: int) -> None:
        look, eye = self._look(i)
        with client.atomic():
            client.camera.position = eye
            client.camera.look_at = look
            client.camera.up_direction = (0.0, 0.0, 1.0)

    def _on_connect(self, client) -> None:
        if self.clip is not None:
            self._aim(client, max(self.shown_frame, 0))

    # ----------------------------------------------------------------------------------------- traces
    def _build_traces(self, clip: ClipView) -> None:
        for h in self._trace_handles:
            h.remove()
        self._trace_handles, self._trace_span = [], []
        t = np.arange(clip.frames) / clip.motion.fps
        colors = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd")
        with self._traces_folder:
            for tr in clip.traces:
                series = [{"label": "time (s)"}]
                series += [{"label": k, "stroke": colors[j % len(colors)], "width": 1.5}
                           for j, k in enumerate(tr.series)]
                series.append({"label": "now", "stroke": "#d62728", "width": 1.5})
                # no NaN reaches uPlot (one NaN blanks the whole plot): undefined values are drawn as 0
                ys = [np.nan_to_num(np.asarray(v, np.float64), nan=0.0, posinf=0.0, neginf=0.0)
                      for v in tr.series.values()]
                lo = min(float(y.min()) for y in ys)
                hi = max(float(y.max()) for y in ys)
                self._trace_span.append((lo, hi if hi > lo else lo + 1.0))
                title = f"{tr.title} ({tr.unit})" if tr.unit else tr.title
                self._trace_handles.append(self.server.gui.add_uplot(
                    data=(t, *ys, np.full(clip.frames, lo)), series=tuple(series), title=title, aspect=2.5,
                    scales={"x": {"time": False}}))

    def _mark_traces(self, i: int) -> None:
        """The current frame as a red spike across each plot (a series at the plot's minimum, its maximum at i)."""
        clip = self.clip
        for h, (lo, hi) in zip(self._trace_handles, self._trace_span, strict=True):
            mark = np.full(clip.frames, lo)
            mark[i] = hi
            h.data = (*h.data[:-1], mark)

    # ---------------------------------------------------------------------------------------- physics
    def run_physics(self) -> None:
        """Feasibility and closed-loop execution of the shown clip (slow: seconds to minutes); when done the clip
        is shown again with the residual trace and the executed motion as a ghost."""
        clip = self.clip
        if clip is None:
            return
        self._status.content = "running the feasibility check and the execution ..."
        try:
            rep = feasibility(clip.motion, clip.emb)
            res = tracker_execute(clip.motion, clip.emb, contacts=rep.contacts)
        except BrSdkError as e:
            self._status.content = f"physics: {e.line()}"
            return
        new = prepare(clip.motion, clip.emb, clip.human, executed=np.asarray(res.qpos), residual=rep.residual_force,
                      title=clip.title)
        self.show(new, frame=max(self.shown_frame, 0))
        self._status.content = (f"feasible: {rep.feasible} · execution: "
                                f"{'to the end' if res.success else 'FAILED'} ({res.frames} frames)")

    def close(self) -> None:
        """Stop the playback thread and the server."""
        self._stop.set()
        self._thread.join(timeout=2)
        self.server.stop()


def load_clip(entry: ClipEntry, gap: float = GAP_M) -> ClipView:
    """Read a manifest entry's robot motion (and its human motion when it can be read) and :func:`prepare` it."""
    if entry.output is None:
        raise ViewerError(f"clip {entry.name} has no output ({entry.error or entry.status})", field="output",
                          fix="it failed before writing a motion; see its error")
    rm = RobotMotion.load(entry.output)
    human, note = None, ""
    if entry.input is not None:
        try:
            human = load_motion(entry.input)
        except BrSdkError as e:
            note = f"human motion not shown: {e.line()}"
    clip = prepare(rm, None, human, title=entry.label(), gap=gap)
    clip.note = note or clip.note
    return clip
