"""Offscreen pictures of the G1 (MuJoCo's renderer; ``MUJOCO_GL=osmesa`` on CPU machines)."""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

from s3.errors import SetupError
from s3.g1_model import G1Model


def render_frame(g1: G1Model, data: mujoco.MjData, width: int = 640, height: int = 480,
                 distance: float = 2.6, azimuth: float = 135.0, elevation: float = -15.0
                 ) -> np.ndarray:
    """(height, width, 3) uint8 RGB image of ``data``, camera tracking the pelvis."""
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    try:
        renderer = mujoco.Renderer(g1.model, height=height, width=width)
    except Exception as exc:  # no GL backend: name the fix
        raise SetupError(f"offscreen rendering is unavailable ({exc}); install libosmesa6 "
                         "and set MUJOCO_GL=osmesa (./s3 does both when it can)") from exc
    try:
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        camera.trackbodyid = g1.pelvis_id
        camera.distance, camera.azimuth, camera.elevation = distance, azimuth, elevation
        renderer.update_scene(data, camera=camera)
        return renderer.render().copy()
    finally:
        renderer.close()


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write an RGB image (H, W, 3) uint8 as PNG."""
    from PIL import Image
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(path)
    return path


def render_reference_strip(g1: G1Model, joint_pos: np.ndarray, base_pos: np.ndarray,
                           base_quat: np.ndarray, path: str | Path, frames: int = 6,
                           size: tuple[int, int] = (320, 400)) -> Path:
    """A row of ``frames`` evenly spaced poses of a G1 reference, posed kinematically.

    ``joint_pos`` (T, 29) rad MuJoCo order, ``base_pos`` (T, 3) m, ``base_quat`` (T, 4) wxyz.
    """
    data = mujoco.MjData(g1.model)
    width, height = size
    tiles = []
    for t in np.linspace(0, joint_pos.shape[0] - 1, frames).astype(int):
        data.qpos[0:3], data.qpos[3:7] = base_pos[t], base_quat[t]
        data.qpos[g1.qpos_adr] = joint_pos[t]
        mujoco.mj_forward(g1.model, data)
        tiles.append(render_frame(g1, data, width=width, height=height, distance=2.4,
                                  azimuth=150.0, elevation=-10.0))
    return save_png(np.concatenate(tiles, axis=1), path)


def render_pose_rows(g1: G1Model, rows: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]],
                     path: str | Path, size: tuple[int, int] = (240, 300)) -> Path:
    """Rows of G1 poses, one row per (label, joint_pos (F, 29) rad MuJoCo order, base_pos
    (F, 3) m, base_quat (F, 4) wxyz), each with the same F instants, the label written on
    the row's first tile: e.g. a reference above what the robot did at the same instants."""
    from PIL import Image, ImageDraw
    data = mujoco.MjData(g1.model)
    width, height = size
    strips = []
    for label, joint_pos, base_pos, base_quat in rows:
        tiles = []
        for t in range(joint_pos.shape[0]):
            data.qpos[0:3], data.qpos[3:7] = base_pos[t], base_quat[t]
            data.qpos[g1.qpos_adr] = joint_pos[t]
            mujoco.mj_forward(g1.model, data)
            tiles.append(render_frame(g1, data, width=width, height=height, distance=2.4,
                                      azimuth=150.0, elevation=-10.0))
        image = Image.fromarray(np.concatenate(tiles, axis=1))
        ImageDraw.Draw(image).text((6, 6), label, fill=(255, 255, 255))
        strips.append(np.asarray(image))
    return save_png(np.concatenate(strips, axis=0), path)


def render_stance(g1: G1Model, path: str | Path) -> Path:
    """Picture of the G1 standing at its default stance."""
    data = g1.make_data()
    return save_png(render_frame(g1, data), path)


def render_skeleton_sheet(clips: list[np.ndarray], path: str | Path, columns: int = 6,
                          titles: list[str] | None = None) -> Path:
    """Contact sheet of human motions: one row per clip ((T, 22, 3) m, Z-up), ``columns``
    evenly spaced frames, side view (x forward, z up) as stick figures."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from s3.humanml3d import KINEMATIC_CHAIN
    rows = len(clips)
    fig, axes = plt.subplots(rows, columns, figsize=(2.0 * columns, 2.6 * rows), squeeze=False)
    for r, joints in enumerate(clips):
        frames = np.linspace(0, joints.shape[0] - 1, columns).astype(int)
        for c, t in enumerate(frames):
            ax = axes[r, c]
            p = joints[t]
            for chain in KINEMATIC_CHAIN:
                ax.plot(p[list(chain), 0] - p[0, 0], p[list(chain), 2], "-o", ms=1.5, lw=1.2)
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_xlim(-0.9, 0.9)
            ax.set_ylim(-0.05, 1.95)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            label = titles[r] if titles else f"clip {r}"
            ax.set_title(f"{label}  t={t / 20:.1f} s", fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=70)
    plt.close(fig)
    return path


def render_travel(g1: G1Model, q: np.ndarray, pos: np.ndarray, quat: np.ndarray, label: str,
                  path: Path, size: tuple[int, int] = (640, 300),
                  framing: np.ndarray | None = None) -> Path:
    """Poses (F, 29) rad / (F, 3) m / (F, 4) wxyz drawn together from one fixed side camera,
    with a 1 m ruler on the floor, so the distance between them shows. ``framing`` (K, 3) m:
    the positions the camera and ruler are placed for (default ``pos``; pass the same to two
    pictures to compare them)."""
    from PIL import Image, ImageDraw
    box = pos if framing is None else framing
    lo, hi = box.min(axis=0), box.max(axis=0)
    width, height = size
    renderer = mujoco.Renderer(g1.model, height=height, width=width)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = (lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, 0.6
    camera.distance, camera.azimuth, camera.elevation = 5.5, 90.0, -12.0
    data = mujoco.MjData(g1.model)

    def render(p, o, joints):
        data.qpos[0:3], data.qpos[3:7], data.qpos[g1.qpos_adr] = p, o, joints
        mujoco.mj_forward(g1.model, data)
        renderer.update_scene(data, camera=camera)
        for x in np.arange(np.floor(lo[0]), np.ceil(hi[0]) + 1.0):  # 1 m ticks
            if renderer.scene.ngeom < renderer.scene.maxgeom:
                mujoco.mjv_initGeom(renderer.scene.geoms[renderer.scene.ngeom],
                                    mujoco.mjtGeom.mjGEOM_BOX, np.array([0.02, 0.4, 0.002]),
                                    np.array([x, lo[1], 0.002]), np.eye(3).ravel(),
                                    np.array([1.0, 0.8, 0.1, 1.0], dtype=np.float32))
                renderer.scene.ngeom += 1
        return renderer.render().astype(int)

    background = render(np.array([0.0, 0.0, -20.0]), quat[0], joints=q[0])
    image = background.copy()
    for p, o, joints in zip(pos, quat, q):
        frame = render(p, o, joints)
        robot = np.abs(frame - background).sum(axis=2) > 30
        image[robot] = frame[robot]
    renderer.close()
    picture = Image.fromarray(image.astype(np.uint8))
    ImageDraw.Draw(picture).text((8, 8), label + "; yellow ticks every 1 m", fill=(255, 255, 255))
    return save_png(np.asarray(picture), path)
