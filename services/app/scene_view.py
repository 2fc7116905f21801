"""The scene view of the feeding app: offscreen renders of the sim's scene (common/render.py) at a few hertz.

One thread owns the OpenGL context and renders the latest joint state and head pose while a page has
asked for a picture in the last few seconds; the web server only hands out the latest PNG.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections.abc import Callable

import numpy as np

from common.config import FeedingConfig
from common.messages import HeadPose, JointState
from common.render import SceneRenderer, SceneState, png_bytes

logger = logging.getLogger(__name__)

PERIOD_S = 1.0  # s of wall time between two renders: software OpenGL takes ~0.4 s of CPU for 480x360 here
IDLE_AFTER_S = 5.0  # s without a request: stop rendering until the next
NICE = 19  # the render thread's nice (the lowest priority): a stop on the page must not queue behind a frame


class SceneView:
    def __init__(
        self,
        cfg: FeedingConfig,
        latest: Callable[[], tuple[JointState | None, HeadPose | None]],
        *,
        camera: str = "side",
        width: int = 320,
        height: int = 240,
    ) -> None:
        self.cfg, self.latest, self.camera, self.size = cfg, latest, camera, (width, height)
        self._png: bytes | None = None
        self._asked = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="app-scene", daemon=True)
        self._thread.start()

    def png(self) -> bytes | None:
        with self._lock:
            self._asked = time.monotonic()
            return self._png

    def _run(self) -> None:
        # Rendering is the least urgent work of the machine: this thread, and the OpenGL worker threads it
        # starts (llvmpipe's, which inherit its nice), take only CPU time the stack and the browser leave idle.
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), NICE)
        try:
            renderer = SceneRenderer(self.cfg, width=self.size[0], height=self.size[1])
        except Exception as exc:  # noqa: BLE001 - no OpenGL here: the page says the view is unavailable
            logger.warning("scene view unavailable (offscreen rendering failed: %s); set MUJOCO_GL=egl", exc)
            return
        with renderer:
            while not self._stop.wait(PERIOD_S):
                with self._lock:
                    idle = time.monotonic() - self._asked > IDLE_AFTER_S
                js, head = self.latest()
                if idle or js is None:
                    continue
                offset = np.array(head.offset) if head is not None else None
                image = renderer.image(SceneState(np.array(js.position), offset), self.camera)
                png = png_bytes(image, level=1)
                with self._lock:
                    self._png = png

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
