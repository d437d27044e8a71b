"""``arrc run --video FILE``: a film of the run from a fixed scene camera, for people to watch afterwards.

Frames are rendered every ``1/fps`` seconds of sim time (not every tick: rendering costs more than a
tick) and written as they come, so an interrupted run still leaves a playable file. The container follows
the file's suffix: ``.mp4`` through imageio-ffmpeg (whose wheel carries its own ffmpeg binary, so nothing
is downloaded), ``.gif`` through imageio's pillow writer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

SUFFIXES = (".mp4", ".gif")


class VideoRecorder:
    """Renders the scene camera at ``fps`` of sim time and appends the frames to ``path``.

    Args:
        cell: a simulated cell (``cell.sim`` gives the PyBullet client and renderer).
        path: output file, ``.mp4`` or ``.gif``.
        fps: frames per second of sim time; the film plays at this rate too (real time).
        size: frame width and height in pixels.
    """

    def __init__(self, cell: Any, path: str | Path, fps: float = 10.0, size: tuple[int, int] = (640, 480)):
        import imageio.v2 as imageio

        from arrc_bt.sim.camera import SceneCamera

        self.path = Path(path)
        if self.path.suffix.lower() not in SUFFIXES:
            raise ValueError(f"--video {path}: use a .mp4 or .gif file name")
        sim = getattr(cell, "sim", None)
        if sim is None:
            raise ValueError("--video needs the simulated cell (there is no scene camera on hardware)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.camera = SceneCamera(sim.client, sim.renderer, width=size[0], height=size[1])
        self.clock = cell.clock
        self.period = 1.0 / fps
        self.next_t = self.clock.now()
        if self.path.suffix.lower() == ".mp4":
            self.writer = imageio.get_writer(str(self.path), fps=fps, codec="libx264", quality=6,
                                             macro_block_size=8, ffmpeg_log_level="error")
        else:
            self.writer = imageio.get_writer(str(self.path), mode="I", duration=1000.0 * self.period, loop=0)
        self.frames = 0

    def sample(self) -> None:
        """Call once per tick; renders only when the next frame is due."""
        if self.clock.now() + 1e-9 < self.next_t:
            return
        self.writer.append_data(np.ascontiguousarray(self.camera.render()))
        self.frames += 1
        self.next_t += self.period

    def close(self) -> None:
        self.writer.close()
