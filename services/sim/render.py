"""Offscreen renders of the feeding scene (``feeding render``), PNG without extra dependencies.

Needs an OpenGL context without a display: run with ``MUJOCO_GL=egl`` (the
``feeding`` CLI sets it when it is unset).
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt

from common.config import FeedingConfig
from common.scene import build_spec, index_scene

CAMERAS = ("overview", "side")


def write_png(path: Path, rgb: npt.NDArray[np.uint8]) -> None:
    """Write an (h, w, 3) uint8 image as an 8-bit RGB PNG."""
    h, w, ch = rgb.shape
    if ch != 3 or rgb.dtype != np.uint8:
        raise ValueError("write_png needs an (h, w, 3) uint8 array")
    raw = b"".join(b"\x00" + rgb[row].tobytes() for row in range(h))

    def chunk(tag: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
    path.write_bytes(png)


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


def render_frames(
    cfg: FeedingConfig,
    out_dir: Path,
    frames: list[tuple[str, npt.NDArray[np.float64]]],
    *,
    cameras: tuple[str, ...] = CAMERAS,
    width: int = 960,
    height: int = 720,
    strip: bool = False,
    show_safety_sphere: bool = True,
) -> list[Path]:
    """Render (label, joints) frames from each camera: one PNG per frame and camera, or with
    ``strip`` one PNG per camera with the frames side by side (label in the file name)."""
    spec = build_spec(cfg)
    spec.visual.global_.offwidth = max(width, 640)
    spec.visual.global_.offheight = max(height, 480)
    model = spec.compile()
    idx = index_scene(model)
    data = mujoco.MjData(model)
    opt = mujoco.MjvOption()
    opt.geomgroup[4] = 1 if show_safety_sphere else 0
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    with mujoco.Renderer(model, height, width) as renderer:
        for cam in cameras:
            images = []
            for label, q in frames:
                data.qpos[idx.arm_qpos] = q
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera=cam, scene_option=opt)
                img = renderer.render()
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
