"""Offscreen renders of the feeding scene (``feeding render``), PNG without extra dependencies.

Needs an OpenGL context without a display: run with ``MUJOCO_GL=egl`` (the
``feeding`` CLI sets it when it is unset).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt

from common.config import FeedingConfig
from common.scene import NECK_JOINTS, build_spec, hand_rest, index_scene

CAMERAS = ("overview", "side")


def write_png(path: Path, rgb: npt.NDArray[np.uint8]) -> None:
    """Write an (h, w, 3) uint8 image as an 8-bit RGB PNG."""
    path.write_bytes(png_bytes(rgb))


def png_bytes(rgb: npt.NDArray[np.uint8], *, level: int = 6) -> bytes:
    """An (h, w, 3) uint8 image as the bytes of an 8-bit RGB PNG."""
    h, w, ch = rgb.shape
    if ch != 3 or rgb.dtype != np.uint8:
        raise ValueError("write_png needs an (h, w, 3) uint8 array")
    raw = b"".join(b"\x00" + rgb[row].tobytes() for row in range(h))

    def chunk(tag: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, level)) + chunk(b"IEND", b"")
    return png


def render_views(
    cfg: FeedingConfig,
    out_dir: Path,
    *,
    joints: npt.ArrayLike | None = None,
    cameras: tuple[str, ...] = CAMERAS,
    width: int = 960,
    height: int = 720,
    show_safety_sphere: bool = True,
) -> list[Path]:
    """Render the scene with the arm at ``joints`` (default: initial) from each camera."""
    q = np.asarray(cfg.sim.initial_positions if joints is None else joints, dtype=np.float64)
    return render_frames(
        cfg, out_dir, [("", q)], cameras=cameras, width=width, height=height, show_safety_sphere=show_safety_sphere
    )


@dataclass(frozen=True, slots=True)
class SceneState:
    """What to draw besides the fixed scene: the arm, the head on its neck, the obstacle hand."""

    q: npt.NDArray[np.float64]  # rad, six arm joints
    head_offset: npt.NDArray[np.float64] | None = None  # m, head displacement from rest (HeadPose.offset); None: rest
    hand: npt.NDArray[np.float64] | None = None  # m, the raised hand's centre in the world; None: on the lap


class SceneRenderer:
    """One offscreen renderer of the feeding scene; ``image`` draws a :class:`SceneState` from a camera."""

    def __init__(self, cfg: FeedingConfig, *, width: int, height: int, show_safety_sphere: bool = True) -> None:
        spec = build_spec(cfg)
        spec.visual.global_.offwidth = max(width, 640)
        spec.visual.global_.offheight = max(height, 480)
        self.model = spec.compile()
        self.idx = index_scene(self.model)
        self.neck_qpos = [int(self.model.joint(n).qposadr[0]) for n in NECK_JOINTS]
        self.data = mujoco.MjData(self.model)
        self.hand_rest = np.array(hand_rest(cfg, "right"))
        self.opt = mujoco.MjvOption()
        self.opt.geomgroup[4] = 1 if show_safety_sphere else 0
        self.renderer = mujoco.Renderer(self.model, height, width)

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.renderer.close()

    def image(self, state: SceneState, camera: str) -> npt.NDArray[np.uint8]:
        """(height, width, 3) RGB of ``state`` seen from ``camera``."""
        d = self.data
        d.qpos[self.idx.arm_qpos] = state.q
        d.qpos[self.neck_qpos] = np.zeros(3) if state.head_offset is None else state.head_offset
        d.mocap_pos[self.idx.hand_mocap] = self.hand_rest if state.hand is None else state.hand
        mujoco.mj_forward(self.model, d)
        self.renderer.update_scene(d, camera=camera, scene_option=self.opt)
        return np.asarray(self.renderer.render(), dtype=np.uint8)


def render_frames(
    cfg: FeedingConfig,
    out_dir: Path,
    frames: Sequence[tuple[str, npt.NDArray[np.float64] | SceneState]],
    *,
    cameras: tuple[str, ...] = CAMERAS,
    width: int = 960,
    height: int = 720,
    strip: bool = False,
    show_safety_sphere: bool = True,
) -> list[Path]:
    """Render (label, joints or scene state) frames from each camera: one PNG per frame and camera,
    or with ``strip`` one PNG per camera with the frames side by side (label in the file name)."""
    states = [(label, f if isinstance(f, SceneState) else SceneState(q=f)) for label, f in frames]
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    with SceneRenderer(cfg, width=width, height=height, show_safety_sphere=show_safety_sphere) as renderer:
        for cam in cameras:
            images = []
            for label, state in states:
                img = renderer.image(state, cam)
                if strip:
                    images.append(img)
                    continue
                path = out_dir / (f"scene_{cam}_{label}.png" if label else f"scene_{cam}.png")
                write_png(path, img)
                paths.append(path)
            if strip and images:
                path = out_dir / f"scene_{cam}_strip.png"
                write_png(path, np.concatenate(images, axis=1))
                paths.append(path)
    return paths
