"""The ``arrc`` sub-commands of this package (registered by :func:`arrc_bt.cli.build_parser`): ``arrc doctor``
and ``arrc emulate``.

Kept free of heavy imports: building the parser must stay instant.
"""

from __future__ import annotations

import argparse
import importlib
import json
import time
from typing import Any

#: The emulators, named by string: the core imports no simulator module.
EMULATORS_MODULE = "arrc_bt.sim.emulators"


def add_parser(sub: Any) -> None:
    """Add this package's sub-commands to the ``arrc`` parser's sub-parsers."""
    p = sub.add_parser("doctor", help="what of the real cell is connected: firmware and SDK versions, and the "
                                      "limits in force on the controller (within about 2 s)")
    p.add_argument("--robot-ip", metavar="IP", help="the xArm controller's IPv4 address")
    p.add_argument("--gripper-port", metavar="PORT", help="the Dynamixel serial device")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser("emulate", help="run the xArm controller and Dynamixel bus emulators on the twin, for "
                                       "`arrc run --cell xarm` in another shell (Ctrl-C stops them)")
    p.add_argument("--scene", default="default", help="the twin's scene (default: default)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--host", metavar="IP", help="loopback address for the controller (default: first free from "
                                                "127.0.0.2; port 502 needs root)")
    p.add_argument("--lockstep", action="store_true",
                   help="physics one control period per servo setpoint (default: real time)")
    p.add_argument("--for", dest="duration", type=float, metavar="S", help="stop after S seconds")
    p.set_defaults(func=cmd_emulate)


def cmd_doctor(args: argparse.Namespace, cfg: Any) -> int:
    from arrc_bt.hardware.doctor import format_report, run_doctor

    report = run_doctor(cfg, robot_ip=args.robot_ip, gripper_port=args.gripper_port)
    print(json.dumps(report, indent=2, default=str) if args.json else format_report(report))
    return 0


def cmd_emulate(args: argparse.Namespace, cfg: Any) -> int:
    try:
        module = importlib.import_module(EMULATORS_MODULE)
    except ImportError as exc:
        print(f"arrc: the emulators need the simulator (pybullet): {exc}")
        return 2
    try:
        emulators = module.start_emulators(cfg, scene=args.scene, seed=args.seed, host=args.host,
                                           realtime=not args.lockstep, devices=("bus",))
    except module.EmulatorError as exc:
        print(f"arrc: {exc}")
        return 2
    with emulators:
        print(f"xArm 850 controller emulator on {emulators.robot_ip} (ports 502, 30002); Dynamixel bus on "
              f"{emulators.gripper_port}; scene {args.scene} (seed {args.seed}), "
              f"{'lockstep' if args.lockstep else 'real-time'} physics")
        print(f"  arrc run --cell xarm --robot-ip {emulators.robot_ip} --gripper-port {emulators.gripper_port} "
              "--camera SERIAL \"pick up the screwdriver and place it on the tray\"")
        print("  (a RealSense software device lives in one process only: for the emulated camera too, use "
              "`arrc run --cell xarm --emulate`)")
        print(f"  arrc doctor --robot-ip {emulators.robot_ip} --gripper-port {emulators.gripper_port}", flush=True)
        try:
            end = None if args.duration is None else time.monotonic() + args.duration
            while end is None or time.monotonic() < end:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
    return 0
