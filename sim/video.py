"""``arrc run --video FILE``: a film of the run from a fixed scene camera, for people to watch afterwards.

Frames are rendered every ``1/fps`` seconds of sim time (not every tick: rendering costs more than a
tick) and written as they come, so an interrupted run still leaves a playable file. The container follows
the file's suffix: ``.mp4`` through imageio-ffmpeg (whose wheel carries its own ffmpeg binary, so nothing
is downloaded), ``.gif`` through imageio's pillow writer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from arrc_bt.sim.camera import SceneCamera
from arrc_bt.sim.cell import SimCell

SUFFIXES = (".mp4", ".gif")


class VideoRecorder:
    """Renders the scene camera at ``fps`` of sim time and appends the frames to ``path``.

    Args:
        cell: the simulated cell (its handles give the PyBullet client and renderer).
        path: output file, ``.mp4`` or ``.gif``.
        fps: frames per second of sim time; the film plays at this rate too (real time).
        size: frame width and height in pixels.
    """

    def __init__(self, cell: SimCell, path: str | Path, fps: float = 10.0, size: tuple[int, int] = (640, 480)):
        import imageio.v2 as imageio

        self.path = Path(path)
        if self.path.suffix.lower() not in SUFFIXES:
            raise ValueError(f"--video {path}: use a .mp4 or .gif file name")
        if not isinstance(cell, SimCell):
            raise ValueError(f"--video needs the simulated cell (there is no scene camera on the "
                             f"{cell.backend!r} backend)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.camera = SceneCamera(cell.handles.client, cell.handles.renderer, width=size[0], height=size[1])
        self.clock = cell.clock
        self.period = 1.0 / fps
        self.next_t = self.clock.now()
        if self.path.suffix.lower() == ".mp4":
            self.writer = imageio.get_writer(str(self.path), fps=fps, codec="libx264", quality=6,
                                             macro_block_size=8, ffmpeg_log_level="error")
        else:
            self.writer = imageio.get_writer(str(self.path), mode="I", duration=1000.0 * self.period, loop=0)
        self.frames = 0

    def __call__(self, runner: object = None) -> None:
        """A runner observer: call once per tick; renders only when the next frame is due."""
        if self.clock.now() + 1e-9 < self.next_t:
            return
        self.writer.append_data(np.ascontiguousarray(self.camera.render()))
        self.frames += 1
        self.next_t += self.period

    def close(self) -> None:
        self.writer.close()
