"""Executors for tests that drive actions directly, wired in one place so a test says only what differs.

- :func:`executor_on`: the executor a run builds (``Session.open``) on a cell the test made (the twin or the
  scripted ports), with its perception (real tag detection unless given) and config.
- :func:`look_down_at`, :func:`map_cells`: a look from straight above an object; the height-map cells in a box.
- :class:`PlacementExecutor`: what placement reads of an executor, without a cell, for exact placement tests.

The default scene's twin shared by a module's tests is the ``twin`` fixture (``conftest.py``).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from arrc_bt.actions import REGISTRY
from arrc_bt.config import Config, load_config
from arrc_bt.context import TaskContext
from arrc_bt.executor import CellExecutor
from arrc_bt.objects import ObjectLibrary, load_objects
from arrc_bt.perception import TagPerception
from arrc_bt.world import WorldModel


def executor_on(cell: Any, config: Config | None = None, perception: Any = None,
                objects: ObjectLibrary | None = None) -> CellExecutor:
    """A :class:`CellExecutor` on ``cell`` with a fresh context and world model; AprilTag perception from the
    config unless ``perception`` is given, the config's object library unless ``objects`` is."""
    from arrc_bt.safety import SafetyMode

    config = config if config is not None else load_config()
    context = TaskContext.create(cell.clock, world=WorldModel.from_config(config))
    return CellExecutor(cell, config, context,
                        perception if perception is not None else TagPerception.from_config(config),
                        objects if objects is not None else load_objects(config.objects_file),
                        SafetyMode.for_cell(cell), actions=REGISTRY)


def map_cells(ex: CellExecutor, x: tuple[float, float], y: tuple[float, float]) -> Any:
    """The executor's height-map cells whose centres lie in the box ``x`` × ``y`` (mm), as a mask."""
    gx, gy = ex.height_map().cell_centres()
    return (gx >= x[0]) & (gx <= x[1]) & (gy >= y[0]) & (gy <= y[1])


def look_down_at(ex: CellExecutor, label: str, dx_mm: float = 0.0, dy_mm: float = 0.0, z_mm: float = 420.0) -> Any:
    """Put the hand straight above where ``label`` truly is (plus ``dx_mm``, ``dy_mm``) at ``z_mm``, looking down,
    and take one look into a fresh scan: the executor's estimate of ``label`` (which the look must have read)."""
    from arrc_bt import kinematics as kin

    cell = ex.cell
    T = cell.ground_truth.object_T(label)
    res = kin.ik(kin.down_pose((T[0, 3] + dx_mm, T[1, 3] + dy_mm, z_mm), 0.0), ex.q(), ex.offset)
    assert res.ok, res.reason
    cell.handles.robot.reset_joints(res.q)
    ex.begin_scan()
    for _ in ex.observe():
        cell.advance(ex.period)
    est = ex.fresh(label)
    assert est is not None, f"the look from above did not read {label}'s tag"
    return est


class PlacementExecutor:
    """What ``PLACE_ON``'s placement reads of the executor, without a cell: what is held, the world's estimates
    (no height map), the plan's steps, the arm at home. Placement decisions are then exact and instant to test.

    Args:
        held: the label in the hand, held as its grasp holds it.
        estimates: the world's estimates by label (anything with ``position``, ``yaw_deg``, ``last_seen``).
        steps: the plan's steps (what the rest of the plan still needs clear); None: no plan.
        below_mm: how far the held object reaches below the TCP (default: its grasp's).
    """

    def __init__(self, held: str, estimates: dict, steps: list | None = None, below_mm: float | None = None):
        import numpy as np

        from arrc_bt.state import Held

        config = load_config()
        library = load_objects(config.objects_file)
        self.config, self.settings, self.objects = config, config.robot.executor, library
        self.offset, self.placed, self.events = tuple(config.gripper.tcp_offset_mm), {}, []
        in_tcp = np.linalg.inv(library[held].grasp_in_object())
        below = float(in_tcp[2, 3]) if below_mm is None else below_mm
        self.state = SimpleNamespace(held=Held(held, below_mm=below, in_tcp=in_tcp),
                                     plans=[SimpleNamespace(steps=list(steps))] if steps is not None else [],
                                     target=lambda label: SimpleNamespace(grasp=None))
        self.cell = SimpleNamespace(gripper=SimpleNamespace(state=lambda: SimpleNamespace(width_mm=50.0)))
        self.world = SimpleNamespace(labels=lambda: list(estimates), estimate=lambda label, now: estimates.get(label),
                                     height_map=None)
        self.context = SimpleNamespace(events=SimpleNamespace(emit=lambda kind, **kw: self.events.append((kind, kw))))
        self._q = np.radians(config.robot.poses.home_joints_deg)

    def spec(self, label: str) -> Any:
        return self.objects[label]

    def object_pose(self, label: str, est: Any) -> Any:
        return CellExecutor.object_pose(self, label, est)    # type: ignore[arg-type]

    def q(self) -> Any:
        return self._q

    def tcp(self) -> Any:
        from arrc_bt import kinematics as kin

        return kin.fk(self._q, self.offset)

    def now(self) -> float:
        return 0.0

    def held_below_mm(self) -> float:
        return self.state.held.below_mm

    @property
    def held(self) -> str | None:
        return self.state.held.label if self.state.held is not None else None
