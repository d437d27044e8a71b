"""Backends behind one factory: ``make_cell(config, backend="sim")`` builds the cell a run drives.

Every backend is a :class:`arrc_bt.ports.Cell` subclass, named in one table, :data:`BACKENDS`, and imported
by module name only when asked for. That is what keeps the core free of the simulator: ``arrc validate``,
``render``, ``schema``, ``plan`` and ``kb`` never import PyBullet, and a machine without it (the real cell's
computer) runs everything but the twin.

The simulator's own tools, which have no meaning on hardware (scene pictures, films of a run from a scene
camera, calibration against a known simulated mount), are reached through one entry, :func:`sim_tools`.

Adding a backend (the real cell next): write a ``Cell`` subclass and a factory
``make_xxx_cell(config, **options) -> Cell``, and add one :class:`Backend` row to :data:`BACKENDS`.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from arrc_bt.config import Config
from arrc_bt.ports import Cell


class BackendError(ValueError):
    """An unknown backend, one that cannot load on this machine, or options it cannot honour."""


@dataclass(frozen=True)
class Backend:
    """One row of the backend table.

    Attributes:
        name: what ``--backend`` takes.
        module: the module holding the factory, imported only when the backend is used.
        factory: ``factory(config, **options) -> Cell`` in that module.
        doc: one line for ``arrc run --help`` and error messages.
        hardware: True when it moves a real arm.
        needs: the packages it imports, named in the error when they are missing.
        physics_hz: a fixed physics rate the control rate must divide (Hz), or None.
        physics_file: the config file whose ``rate_hz`` sets that rate instead, when the config folder has it.
        run_options: the ``arrc run`` options (:class:`arrc_bt.pipeline.RunOptions` fields) it takes as
            factory keywords.
    """

    name: str
    module: str
    factory: str
    doc: str
    hardware: bool = False
    needs: tuple[str, ...] = ()
    physics_hz: float | None = None
    physics_file: str | None = None
    run_options: tuple[str, ...] = ()


#: Every backend by name. ``physics_hz`` of ``sim`` is ``arrc_bt.sim.ports.PHYSICS_HZ``, the rate without a
#: ``physics.yaml``, repeated here so that checking a control rate does not import PyBullet (a test keeps the two
#: equal).
BACKENDS: dict[str, Backend] = {
    "sim": Backend("sim", "arrc_bt.sim.cell", "make_sim_cell", "the PyBullet twin (scene, seed, gui, renderer)",
                   needs=("pybullet",), physics_hz=240.0, physics_file="physics.yaml",
                   run_options=("scene", "seed", "gui", "renderer", "faults")),
    "xarm": Backend("xarm", "arrc_bt.hardware.cell", "make_xarm_cell",
                    "the real cell: xArm 850, Dynamixel gripper, RealSense (robot_ip, gripper_port, camera; "
                    "emulate: the same SDKs on emulators driven by the twin)",
                    hardware=True, needs=("xarm-python-sdk", "dynamixel-sdk", "pyrealsense2"),
                    run_options=("robot_ip", "gripper_port", "camera", "dry_run", "clear_errors", "emulate", "scene",
                                 "seed", "renderer")),
}
DEFAULT_BACKEND = "sim"


def get_backend(name: str) -> Backend:
    """The table row for ``name``.

    Raises:
        BackendError: ``name`` is not in :data:`BACKENDS` (the message lists the known ones).
    """
    try:
        return BACKENDS[name]
    except KeyError:
        known = ", ".join(f"{b.name} ({b.doc})" for b in BACKENDS.values())
        raise BackendError(f"unknown backend {name!r} (known backends: {known})") from None


def make_cell(config: Config, backend: str = DEFAULT_BACKEND, **options: Any) -> Cell:
    """Build the cell of ``backend`` for ``config``.

    Args:
        config: the cell's configuration (limits, ports, scenes).
        backend: a name in :data:`BACKENDS`.
        **options: the backend's own options (sim: ``scene``, ``seed``, ``gui``, ``renderer``,
            ``camera_noise``, ``with_robot``).

    Returns:
        A ready :class:`arrc_bt.ports.Cell`; close it (or use it in a ``with`` block) when done.

    Raises:
        BackendError: an unknown backend, a backend whose packages are missing, or an option it does not take.
        ConfigError: the configuration (e.g. the scene file) is wrong.
    """
    row = get_backend(backend)
    factory = getattr(_load(row.module, row), row.factory)
    try:
        inspect.signature(factory).bind(config, **options)
    except TypeError as exc:
        raise BackendError(f"backend {row.name!r}: {exc}") from None
    cell = factory(config, **options)
    if not isinstance(cell, Cell):
        raise BackendError(f"backend {row.name!r}: {row.module}.{row.factory} returned {type(cell).__name__}, "
                           "not an arrc_bt.ports.Cell")
    if cell.is_hardware != row.hardware:     # the caps-off ablation is refused by this flag: it must not lie
        cell.close()
        raise BackendError(f"backend {row.name!r} is declared {'hardware' if row.hardware else 'simulated'} but its "
                           f"cell says is_hardware={cell.is_hardware}")
    return cell


def check_rate(backend_name: str, rate_hz: float, config_root: str | Path | None = None) -> str | None:
    """Why ``rate_hz`` cannot drive ``backend_name``, or None when it can.

    A backend with a fixed physics rate needs a control rate that divides it: an uneven number of physics
    steps per tick makes measured speeds jitter. The rate is the backend's ``physics_file``'s ``rate_hz`` in
    ``config_root`` when it sets one (the cell validates the whole file when it is built).
    """
    row = get_backend(backend_name)
    hz = _physics_hz(row, config_root)
    if hz is None:
        return None if rate_hz > 0 else f"control rate {rate_hz:g} Hz must be > 0"
    steps = hz / rate_hz if rate_hz > 0 else 0.0
    if steps >= 1 and abs(steps - round(steps)) <= 1e-6:
        return None
    divisors = ", ".join(f"{hz / n:g}" for n in (1, 2, 3, 4, 5, 6, 8, 10))
    return (f"control rate {rate_hz:g} Hz: the {row.name} backend steps physics at {hz:g} Hz, so the rate must "
            f"divide it (e.g. {divisors}); an uneven tick makes measured speeds jitter")


def _physics_hz(row: Backend, config_root: str | Path | None) -> float | None:
    if row.physics_file is None or config_root is None:
        return row.physics_hz
    path = Path(config_root) / row.physics_file
    if not path.is_file():
        return row.physics_hz
    import yaml

    try:
        value = (yaml.safe_load(path.read_text(encoding="utf-8")) or {}).get("rate_hz", row.physics_hz)
        return float(value)
    except (yaml.YAMLError, AttributeError, TypeError, ValueError):
        return row.physics_hz           # the cell's own loader names the file and key when it is built


@dataclass(frozen=True)
class SimTools:
    """The simulator-only tools, for the commands that exist only in the twin.

    Attributes:
        scene_show: ``scene_show(config, name, seed, out_dir, renderer=...) -> list[Path]`` (``arrc scene show``).
        video_recorder: ``VideoRecorder(cell, path, fps=..., size=...)``, a runner observer (``arrc run --video``).
        calibrate_hand_eye: ``calibrate_hand_eye_sim(config, n_poses, seed, write, scene, ...)``
            (``arrc calibrate hand-eye``).
        video_suffixes: the film formats ``--video`` writes.
    """

    scene_show: Any
    video_recorder: Any
    calibrate_hand_eye: Any
    video_suffixes: tuple[str, ...]


def sim_tools() -> SimTools:
    """The simulator's own tools, imported now.

    Raises:
        BackendError: PyBullet (or another simulator dependency) is missing on this machine.
    """
    row = BACKENDS["sim"]
    show = _load("arrc_bt.sim.show", row)
    video = _load("arrc_bt.sim.video", row)
    calibration = _load("arrc_bt.sim.calibration", row)
    return SimTools(show.scene_show, video.VideoRecorder, calibration.calibrate_hand_eye_sim, video.SUFFIXES)


def _load(module: str, row: Backend) -> ModuleType:
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        missing = getattr(exc, "name", None) or str(exc)
        needs = f" (it needs {', '.join(row.needs)})" if row.needs else ""
        raise BackendError(f"backend {row.name!r} cannot load on this machine{needs}: {missing}: {exc}") from None
