"""The ``arrc`` sub-commands of this package (registered by :func:`arrc_bt.cli.build_parser`).

Kept free of heavy imports: building the parser must stay instant; the web stack loads only in ``arrc serve``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_USAGE = 0, 2


def add_parser(sub: Any) -> None:
    """Add this package's sub-commands to the ``arrc`` parser's sub-parsers."""
    p = sub.add_parser("serve", help="the operator's web station: plan, review, run, watch live, stop, replay",
                       description="One process keeps the embedding model, the knowledge store and the planner "
                                   "warm and serves the station's page. Binds loopback unless told otherwise; any "
                                   "other address needs --token.")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, loopback)")
    p.add_argument("--port", type=int, default=8765, help="port (default 8765)")
    p.add_argument("--token", default=None,
                   help="required on every request (open the page as /?token=T); mandatory beyond loopback")
    p.add_argument("--runs", default="runs", help="the runs folder: where runs are recorded and replayed from")
    p.add_argument("--backend", default="sim", help="the cell (default sim, the PyBullet twin)")
    p.add_argument("--scene", default="default", help="the twin's scene for new runs (the page may pick another)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--planner", default="offline", help="offline | anthropic | openai (keys from the environment)")
    p.add_argument("--knowledge", default=None, help="knowledge folder (default: the shipped one)")
    p.add_argument("--kb-store", default=None, help="embedded Chroma store folder")
    p.add_argument("--confirm", action="store_true", help="ask on the page before every high-risk step")
    p.add_argument("--rate-hz", type=float, default=20.0, help="most live updates per second per page (≤ 60)")
    p.add_argument("--pace", type=float, default=1.0,
                   help="the twin's speed against the wall clock (default 1: as the real arm would move, so what the "
                        "page shows and Stop act in real time; 0: as fast as the machine runs it)")
    p.set_defaults(func=cmd_serve)


def cmd_serve(args: argparse.Namespace, cfg: Any) -> int:
    """Check the binding, warm the station, then serve until Ctrl-C (the active run is stopped safely first)."""
    from arrc_bt.serve.security import check_bind, is_loopback

    why = check_bind(args.host, args.token)
    if why is None and not 0 < args.port < 65536:
        why = f"--port {args.port}: out of range 1..65535"
    if why is None and not 0 < args.rate_hz <= 60:
        why = f"--rate-hz {args.rate_hz:g}: out of range (0, 60]"
    if why is None and not 0 <= args.pace <= 1000:
        why = f"--pace {args.pace:g}: out of range [0, 1000] (0: as fast as the machine runs the twin)"
    if why is None and args.scene not in cfg.scene_names():
        why = f"--scene {args.scene!r}: unknown (known: {', '.join(cfg.scene_names())})"
    if why is not None:
        print(f"arrc serve: {why}", file=sys.stderr)
        return EXIT_USAGE
    try:
        import uvicorn

        from arrc_bt.serve.app import create_app
        from arrc_bt.serve.station import Station, StationSettings
    except ImportError as err:
        print(f"arrc serve: the web stack is missing ({err.name}); install it with: pip install 'arrc-bt[serve]'",
              file=sys.stderr)
        return EXIT_USAGE
    settings = StationSettings(runs=Path(args.runs), backend=args.backend, scene=args.scene, seed=args.seed,
                               planner=args.planner, knowledge=Path(args.knowledge) if args.knowledge else None,
                               kb_store=Path(args.kb_store) if args.kb_store else None, confirm=args.confirm,
                               rate_hz=args.rate_hz, pace=args.pace or None)
    station = Station(cfg, settings)
    print("arrc serve: warming the embedding model, the knowledge store and the planner ...", flush=True)
    timings = station.warm()
    print("arrc serve: warm (" + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()) + ")", flush=True)
    app = create_app(station, token=args.token, loopback=is_loopback(args.host))
    shown = f"[{args.host}]" if ":" in args.host else args.host
    print(f"arrc serve: open http://{shown}:{args.port}/{'?token=…' if args.token else ''}  (Ctrl-C stops)",
          flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning", ws="websockets-sansio")
    return EXIT_OK
