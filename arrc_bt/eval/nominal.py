"""The ``scripted`` baseline's eyes: the scene file's nominal poses instead of perception.

A scripted cell (the paper's baseline) knows where things were put and never looks. ``NominalPerception`` takes
the place of :class:`arrc_bt.perception.TagPerception` in the executor: every "observation" is each tagged
object's tag where the scene file (resolved for the trial's seed) put it, whatever the frame shows. The frame
is never read, so the run record's observations say ``source: nominal`` and the tag detector never runs. What the
baseline cannot know (an object that settled, slid or was knocked) is exactly what it is measured against.
"""

from __future__ import annotations

import math

import numpy as np

from arrc_bt.config import Config
from arrc_bt.perception import Observation
from arrc_bt.ports import Frame
from arrc_bt.scene import Layout, load_layout

#: The ablation switch (``RunOptions.ablations``) that puts nominal poses in place of perception.
NOMINAL_POSES = "nominal-poses"


class NominalPerception:
    """Observations from the scene layout, one per tagged object, at the frame's stamp."""

    source = "nominal"

    def __init__(self, layout: Layout):
        self.layout = layout
        self.calls = 0
        top = layout.library.table.top_z_mm
        self._tags: list[tuple[int, str, np.ndarray]] = []
        for placed in layout.objects:
            if placed.spec.tag is None:
                continue
            T = placed.T_world_object(top) @ placed.spec.tag_in_object()
            self._tags.append((placed.spec.tag.id, placed.label, T))

    @classmethod
    def for_scene(cls, config: Config, scene: str, seed: int) -> NominalPerception:
        return cls(load_layout(config, scene, seed))

    def observe(self, frame: Frame) -> list[Observation]:
        """The nominal tag of every tagged object; ``frame`` only lends its stamp (it is never read)."""
        self.calls += 1
        return self.observations(frame.stamp)

    def observations(self, stamp: float) -> list[Observation]:
        """The nominal tag of every tagged object, stamped ``stamp``."""
        return [Observation(tag_id=tag_id, label=label, bbox=(0.0, 0.0, 0.0, 0.0),
                            position_mm=tuple(float(v) for v in T[:3, 3]),  # type: ignore[arg-type]
                            yaw_deg=math.degrees(math.atan2(T[1, 0], T[0, 0])), confidence=1.0,
                            stamp=stamp, pixel_size=math.nan, depth_spread_mm=math.nan,
                            source=self.source, consistent=True, hamming=0, decision_margin=math.nan,
                            R_base_tag=T[:3, :3].copy())
                for tag_id, label, T in self._tags]
