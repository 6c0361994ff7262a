"""The operator console's 3D view: the G1 meshes playing a candidate's retargeted reference and
its simulated rollout side by side, with play, pause and a time slider, and the base-tracking
and joint-error curves under them. Built on viser (its own web server; the console's page
embeds it).

The meshes are the G1 model's own (the cached mjlab asset folder, ``s3.g1_model``); every
mesh geom is drawn at the world pose MuJoCo's kinematics give it for each frame.
Shapes: joint_pos (T, 29) rad MuJoCo order, base_pos (T, 3) m world, base_quat (T, 4) wxyz.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import mujoco
import numpy as np
import viser

from s3.g1_model import G1Model
from s3.robot_reference import RobotReference
from s3.stance_blend import with_stance_blends

SIDE_BY_SIDE_M = 1.0
"""y offset of the rollout beside the reference."""
REFERENCE_COLOR = (90, 140, 230)
ROLLOUT_COLOR = (230, 150, 60)
MESH_CELL_M = 0.01
"""Vertex-clustering cell of the drawn meshes: the G1's meshes hold ~390,000 triangles, too
many for a browser without a GPU (software WebGL); at 1 cm they keep their shape with ~10x
fewer."""


@dataclass(frozen=True)
class Trajectory:
    """One body trajectory to draw: ``joint_pos`` (T, 29) rad, ``base_pos`` (T, 3) m,
    ``base_quat`` (T, 4) wxyz, at ``fps``."""

    joint_pos: np.ndarray
    base_pos: np.ndarray
    base_quat: np.ndarray
    fps: float


def executed_reference(ref: RobotReference, g1: G1Model) -> Trajectory:
    """``ref`` as the verifier rolls it out and the bridge streams it, with its stance blends
    (``s3.stance_blend``): its frame k is the one the rollout's frame k tracked."""
    timeline = with_stance_blends(ref, g1).reference
    return Trajectory(timeline.joint_pos, timeline.base_pos, timeline.base_quat, timeline.fps)


def tracking_curves(ref: Trajectory, sim: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (T,) s, base error (T,) m horizontal pelvis distance, joint error (T,) rad mean
    absolute) over the frames both have."""
    n = min(len(ref.joint_pos), len(sim.joint_pos))
    t = np.arange(n) / ref.fps
    base = np.linalg.norm(sim.base_pos[:n, :2] - ref.base_pos[:n, :2], axis=1)
    joints = np.mean(np.abs(sim.joint_pos[:n] - ref.joint_pos[:n]), axis=1)
    return t, base, joints


def mesh_geoms(model: mujoco.MjModel) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(geom id, vertices (V, 3) m in the geom frame, faces (F, 3)) of every mesh geom."""
    out = []
    for g in range(model.ngeom):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        m = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
        f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
        out.append((g, model.mesh_vert[v0:v0 + nv].copy(), model.mesh_face[f0:f0 + nf].copy()))
    return out


def decimate(vertices: np.ndarray, faces: np.ndarray,
             cell_m: float = MESH_CELL_M) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: vertices (V, 3) m in one ``cell_m`` cube merge into their mean;
    faces (F, 3) that collapse are dropped. Returns (vertices (V', 3), faces (F', 3))."""
    cells = np.floor(vertices / cell_m).astype(np.int64)
    _, cluster, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.reshape(-1)
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, cluster, vertices)
    merged /= counts[:, None]
    f = cluster[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[keep]
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    return merged, f[np.sort(first)]


def geom_poses(g1: G1Model, traj: Trajectory, geoms: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """World poses of ``geoms`` per frame: positions (T, G, 3) m, orientations (T, G, 4) wxyz."""
    data = mujoco.MjData(g1.model)
    T = len(traj.joint_pos)
    pos = np.zeros((T, len(geoms), 3))
    quat = np.zeros((T, len(geoms), 4))
    for t in range(T):
        data.qpos[:3] = traj.base_pos[t]
        data.qpos[3:7] = traj.base_quat[t]
        data.qpos[g1.qpos_adr] = traj.joint_pos[t]
        mujoco.mj_kinematics(g1.model, data)
        for i, g in enumerate(geoms):
            pos[t, i] = data.geom_xpos[g]
            mujoco.mju_mat2Quat(quat[t, i], data.geom_xmat[g])
    return pos, quat


class CandidateView:
    """The viser scene and its controls; :meth:`show` swaps in another candidate."""

    def __init__(self, g1: G1Model, host: str = "127.0.0.1", port: int = 8081) -> None:
        self.g1 = g1
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.geoms = [(g, *decimate(v, f)) for g, v, f in mesh_geoms(g1.model)]
        self._lock = threading.Lock()
        self.frames = 0
        self.fps = 50.0
        self.poses: list[tuple[np.ndarray, np.ndarray]] = []
        self.handles: list[list] = []
        for side, color, dy in (("reference", REFERENCE_COLOR, 0.0),
                                ("rollout", ROLLOUT_COLOR, SIDE_BY_SIDE_M)):
            frame = self.server.scene.add_frame(f"/{side}", position=(0.0, dy, 0.0),
                                                show_axes=False)
            self.handles.append([
                self.server.scene.add_mesh_simple(f"/{side}/g{g}", vertices=v.astype(np.float32),
                                                  faces=f.astype(np.uint32), color=color,
                                                  cast_shadow=False, receive_shadow=False)
                for g, v, f in self.geoms])
            del frame
        self.server.scene.add_grid("/ground", width=6.0, height=6.0)
        self.server.scene.configure_default_lights(cast_shadow=False)  # cheaper to draw
        gui = self.server.gui
        self.title = gui.add_markdown("no candidate shown yet")
        self.playing = gui.add_checkbox("play", initial_value=False)
        self.time = gui.add_slider("time [s]", min=0.0, max=1.0, step=0.02, initial_value=0.0)
        self.time.on_update(lambda _: self._draw())
        self.plot = None
        self._stop = threading.Event()
        threading.Thread(target=self._play, daemon=True).start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    def show(self, title: str, reference: Trajectory, rollout: Trajectory | None) -> None:
        """Play ``reference`` beside ``rollout`` (the reference twice when there is none)."""
        pose_ids = [g for g, _, _ in self.geoms]
        sim = rollout if rollout is not None else reference
        with self._lock:
            self.poses = [geom_poses(self.g1, reference, pose_ids),
                          geom_poses(self.g1, sim, pose_ids)]
            self.frames = min(len(reference.joint_pos), len(sim.joint_pos))
            self.fps = reference.fps
        self.title.content = (f"**{title}** · left (blue): reference · right (orange): "
                              + ("simulated rollout" if rollout is not None else
                                 "no rollout carried (the reference again)"))
        self.time.max = max(0.02, (self.frames - 1) / self.fps)
        self.time.value = 0.0
        if self.plot is not None:
            self.plot.remove()
        if rollout is not None:
            t, base, joints = tracking_curves(reference, rollout)
            self.plot = self.server.gui.add_uplot(
                data=(t, base, joints),
                series=({"label": "t [s]"}, {"label": "base error [m]", "stroke": "red"},
                        {"label": "joint error [rad]", "stroke": "blue"}),
                scales={"x": {"time": False, "auto": True}, "y": {"auto": True}},
                title="tracking: base (m) and mean joint (rad) error", aspect=1.6)
        else:
            self.plot = None
        self._draw()

    def _draw(self) -> None:
        with self._lock:
            if not self.frames:
                return
            t = int(round(self.time.value * self.fps))
            t = min(max(t, 0), self.frames - 1)
            with self.server.atomic():
                for handles, (pos, quat) in zip(self.handles, self.poses):
                    for i, h in enumerate(handles):
                        h.position = pos[t, i]
                        h.wxyz = quat[t, i]

    def _play(self) -> None:
        while not self._stop.wait(1.0 / 25.0):
            if self.playing.value and self.frames:
                nxt = self.time.value + 1.0 / 25.0
                self.time.value = 0.0 if nxt > self.time.max else round(nxt, 2)
                self._draw()

    def stop(self) -> None:
        self._stop.set()
        self.server.stop()
