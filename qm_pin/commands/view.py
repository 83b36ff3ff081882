"""``qm-pin view``: show a results file or a configuration in the browser (Meshcat).

Live (default): a Meshcat server on 127.0.0.1 (another address only with ``--host``, with a
warning), the URL printed, until Ctrl-C.  ``--html FILE``: one standalone HTML file that
plays offline, then exit.  Without RESULTS the model is shown at the configuration given by
``--th1 --th2 --roll --pitch --yaw`` (degrees), for checking the geometry.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
import webbrowser
from pathlib import Path

from ..infra.checks import arg_float, arg_int, host, number, output_file
from ..infra.errors import QmPinError
from ..infra.interrupt import handled
from ..model.params import TABLE_II, Params
from . import options as O

# The viewer (meshcat, pinocchio.visualize) takes ~2 s to import: it is imported inside the
# functions that need it, so that `qm-pin validate` and the others start fast.
ANGLES = ("th1", "th2", "roll", "pitch", "yaw")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view", help="3-D browser viewer (Meshcat): play a results file or show a configuration",
        description=__doc__)
    p.add_argument("results", nargs="?", metavar="RESULTS",
                   help="results .npz (t, q, optional ee_position, ee_desired, targets, "
                        "rotor_speed or thrust) (default: none, show one configuration)")
    p.add_argument("--html", metavar="FILE", help="write a standalone HTML file and exit "
                   "(default: serve the page live)")
    p.add_argument("--open", action="store_true", help="open the page in the web browser")
    p.add_argument("--speed", type=arg_float(), default=1.0,
                   help="playback speed, 1 = real time (default: %(default)s)")
    p.add_argument("--fps", type=arg_float(), default=None,
                   help="animation keyframes per second of playback (default: "
                        "qm_pin.viewer.DEFAULT_FPS)")
    p.add_argument("--host", default=None,
                   help="address the live server listens on (default: 127.0.0.1 only)")
    p.add_argument("--port", type=arg_int(), default=None,
                   help="web port of the live server (default: first free from 7000)")
    p.add_argument("--frames", action="store_true",
                   help="draw the body, joint and end-effector frames as triads")
    p.add_argument("--follow", action="store_true",
                   help="the camera follows the vehicle (results only): the orbit centre "
                        "rides on the body and the robot fills the view")
    O.add(p, "--params", default_text="Table II")
    for name in ANGLES:
        p.add_argument(f"--{name}", type=arg_float(), default=None, metavar="DEG",
                       help=f"{name} in degrees (configuration view only) (default: 0)")
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> None:
    from ..viewer import MAX_ANGLE
    from ..viewer.results import MAX_FPS, MAX_SPEED, MIN_SPEED

    number("--speed", args.speed, MIN_SPEED, MAX_SPEED)
    if args.fps is not None:
        number("--fps", args.fps, 0.0, MAX_FPS, lo_open=True, unit="frames/s")
    for name in ANGLES:
        if getattr(args, name) is not None:
            number(f"--{name}", getattr(args, name), -math.degrees(MAX_ANGLE),
                   math.degrees(MAX_ANGLE), unit="degrees")
    if args.html:
        output_file("--html", args.html)
    if args.host is not None:
        host("--host", args.host)
    given = [f"--{n}" for n in ANGLES if getattr(args, n) is not None]
    if args.results and given:
        raise QmPinError(f"{', '.join(given)}: joint angles and attitude are for the "
                         "configuration view, without RESULTS")
    if args.follow and not args.results:
        raise QmPinError("--follow: the camera follows a motion; give a RESULTS file")
    if args.port is not None and not 0 < args.port < 65536:
        raise QmPinError(f"--port must be in 1..65535, got {args.port}")


def _q(args: argparse.Namespace):
    from ..viewer import configuration

    deg = {n: math.radians(getattr(args, n) or 0.0) for n in ANGLES}
    return configuration(**deg)


def run(args: argparse.Namespace) -> int:
    _check(args)
    if args.fps is None:
        from ..viewer import DEFAULT_FPS

        args.fps = DEFAULT_FPS
    params = Params.from_toml(args.params) if args.params else TABLE_II
    if args.html:
        return _write_html(args, params)
    return _serve(args, params)


def _write_html(args: argparse.Namespace, params: Params) -> int:
    from ..infra.atomic import OutputSet
    from ..viewer import configuration_html, export_html

    with OutputSet(files=(args.html,)):  # committed as the run's output
        if args.results:
            path = export_html(args.results, args.html, speed=args.speed, fps=args.fps,
                               params=params, frames=args.frames, follow=args.follow)
        else:
            path = configuration_html(_q(args), args.html, params, frames=args.frames)
    print(f"wrote {path} (standalone: open it in a browser, no server needed)")
    if args.open:
        webbrowser.open(Path(path).resolve().as_uri(), new=2)
    return 0


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _serve(args: argparse.Namespace, params: Params) -> int:
    from ..viewer import show_configuration, show_motion, start_live
    from ..viewer.server import LOOPBACK, is_loopback

    host = args.host or LOOPBACK
    if not is_loopback(host):
        print(f"qm-pin: warning: the viewer listens on {host}: anyone who can reach this "
              "machine on that address can open it", file=sys.stderr)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    server = None
    try:
        server, vis = start_live(host, args.port)
        if args.results:
            show_motion(vis, args.results, speed=args.speed, fps=args.fps, params=params,
                        frames=args.frames, follow=args.follow)
        else:
            show_configuration(vis, _q(args), params, frames=args.frames)
        print(f"viewer at {server.web_url}  (Ctrl-C to stop)", flush=True)
        if args.open:
            webbrowser.open(server.web_url, new=2)
        while server.process.poll() is None:
            time.sleep(0.3)
        raise QmPinError("the viewer server stopped unexpectedly")
    except KeyboardInterrupt:
        handled()  # Ctrl-C is how the live viewer ends: exit 0
        print("viewer stopped", flush=True)
        return 0
    finally:
        if server is not None:
            server.stop()
        signal.signal(signal.SIGTERM, previous)
