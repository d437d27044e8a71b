"""The emulated cell for ``arrc run --cell xarm --emulate`` and the end-to-end tests.

:class:`EmulatorProcess` starts the twin in a child process (``arrc_bt.sim.emulators.twin.serve``: PyBullet
holds the interpreter lock while it steps and renders, so nothing that must answer promptly may share its
process) and, in this one, the xArm controller on loopback and the RealSense software device, with the
Dynamixel bus on a pty in a process of its own, all driving the twin through
:class:`arrc_bt.sim.emulators.RemoteTwin`. The real SDK
adapters then connect to the three exactly as to the real devices. It also gives what only a test or an
evaluation may read: the twin's ground truth (:attr:`EmulatorProcess.truth`) and the emulators themselves
for fault injection (:attr:`EmulatorProcess.emulators`).

The simulator is named here only by string: the core imports no simulator module.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import secrets
import subprocess
import sys
import tempfile
from multiprocessing.connection import Listener
from pathlib import Path
from typing import Any

from arrc_bt.config import Config
from arrc_bt.hardware.codes import HardwareError

EMULATORS_MODULE = "arrc_bt.sim.emulators"
START_TIMEOUT_S = 120.0


class EmulatorProcess:
    """The twin in a child process; the device emulators and the camera's software device in this one.

    Args:
        config: the cell configuration (its folder is handed to the child).
        scene, seed, renderer: the twin's scene.
        realtime: physics on the wall clock; False: in lockstep with the servo setpoints.
        **xarm_options: for the controller emulator (``tcp_offset_mm``, ``fence_readback``, ``report_hz``).

    Attributes:
        emulators: the running :class:`arrc_bt.sim.emulators.Emulators` (``xarm``, ``bus``, ``camera``) for
            fault injection; ``truth``: the twin's ground truth.

    Raises:
        HardwareError: the twin or an emulator failed to start (the reason is in the message).
    """

    def __init__(self, config: Config, scene: str = "default", seed: int = 0, renderer: str = "auto",
                 realtime: bool = False, **xarm_options: Any):
        module = _module()
        self._dir = tempfile.mkdtemp(prefix="arrc-twin-")
        self.proc, conn = _spawn_twin(self._dir, config, scene, seed, renderer, realtime)
        if not conn.poll(START_TIMEOUT_S):
            self._kill()
            raise HardwareError(f"the twin process did not start within {START_TIMEOUT_S:g} s")
        status, ready = conn.recv()
        if status == "error":
            self._kill()
            raise HardwareError(f"the twin did not start: {type(ready).__name__}: {ready}")
        self.twin = module.RemoteTwin(conn, config, ready)
        try:
            self.emulators = module.start_emulators(config, twin=self.twin, realtime=realtime, **xarm_options)
        except BaseException:
            self.twin.close()
            self._kill()
            raise
        self.truth = self.twin.ground_truth
        self.notes = list(self.emulators.notes)

    @property
    def robot_ip(self) -> str:
        return self.emulators.robot_ip

    @property
    def gripper_port(self) -> str | None:
        return self.emulators.gripper_port

    @property
    def camera_device(self) -> Any:
        return self.emulators.camera_device

    def expose(self) -> None:
        """Have the emulated camera expose its next frame pairs (see ``arrc_bt.sim.emulators``)."""
        self.emulators.expose()

    def close(self) -> None:
        """Stop the emulators here and the twin process. Safe to call twice."""
        with contextlib.suppress(Exception):
            self.emulators.close()
        try:
            self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self._kill()
        with contextlib.suppress(OSError):
            os.rmdir(self._dir)

    def _kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5.0)


def _spawn_twin(folder: str, config: Config, scene: str, seed: int, renderer: str,
                realtime: bool) -> tuple[subprocess.Popen, Any]:
    """Start ``python -c 'serve_at(...)'`` and accept its connection on a private Unix socket."""
    address, key = str(Path(folder) / "sock"), secrets.token_bytes(16)
    listener = Listener(address, family="AF_UNIX", authkey=key)
    args = json.dumps({"address": address, "config": str(config.root), "scene": scene, "seed": seed,
                       "renderer": renderer, "realtime": realtime})
    code = f"import sys; from {EMULATORS_MODULE}.twin import serve_at; serve_at(sys.argv[1])"
    proc = subprocess.Popen([sys.executable, "-X", "faulthandler", "-c", code, args], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, env={**os.environ, "ARRC_EMULATOR_KEY": key.hex()})
    try:
        listener._listener._socket.settimeout(START_TIMEOUT_S)
        return proc, listener.accept()
    except OSError as exc:
        proc.kill()
        raise HardwareError(f"the twin process did not connect back: {exc}") from None
    finally:
        listener.close()


def _module() -> Any:
    try:
        return importlib.import_module(EMULATORS_MODULE)
    except ImportError as exc:
        raise HardwareError(f"the emulators need the simulator (pybullet): {exc}") from None
