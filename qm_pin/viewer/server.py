"""A Meshcat server bound to one address (loopback by default), in a child process we own.

meshcat 0.3.2's own server listens on all interfaces (tornado's ``listen`` gets no address)
and outlives its parent.  Here the web server listens on ``host`` only (127.0.0.1 unless the
user asks otherwise), the ZMQ command socket always on 127.0.0.1, and the child process
exits when its parent dies; :class:`MeshcatServer` kills it on ``stop()``, at exit and on
SIGTERM.

Run as ``python -m qm_pin.viewer.server --host H --port P --parent PID``; it prints
``zmq_url=...`` and ``web_url=...`` lines, as meshcat-server does.
"""

from __future__ import annotations

import argparse
import atexit
import ipaddress
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field

from ..infra.errors import QmPinError

LOOPBACK = "127.0.0.1"
#: First port tried for the web page when none is given (meshcat's default).
DEFAULT_WEB_PORT = 7000
START_TIMEOUT = 20.0  # s


class ServerError(QmPinError):
    """The viewer server could not start (port taken, bad host)."""


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and 'localhost'."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _bridge_class():
    """meshcat's ZMQWebSocketBridge with its web server bound to one address."""
    import tornado.web
    from meshcat.servers.zmqserver import (
        VIEWER_HTML,
        VIEWER_ROOT,
        StaticFileHandlerNoCache,
        WebSocketHandler,
        ZMQWebSocketBridge,
    )

    class BoundApplication(tornado.web.Application):
        address = LOOPBACK

        def listen(self, port, address=None, **kwargs):  # noqa: D401 - tornado signature
            return super().listen(port, address=self.address, **kwargs)

    class BoundBridge(ZMQWebSocketBridge):
        web_host = LOOPBACK

        def make_app(self):
            app = BoundApplication([
                (r"/static/(.*)", StaticFileHandlerNoCache,
                 {"path": VIEWER_ROOT, "default_filename": VIEWER_HTML}),
                (r"/", WebSocketHandler, {"bridge": self}),
            ])
            app.address = self.web_host
            return app

    return BoundBridge


def _watch_parent(parent: int, ioloop) -> None:
    """Stop the ioloop when the parent process is gone (polled every 0.5 s)."""
    from tornado.ioloop import PeriodicCallback

    def check() -> None:
        if parent and os.getppid() != parent:
            ioloop.stop()

    PeriodicCallback(check, 500).start()


def serve(host: str, port: int | None, parent: int) -> None:
    """Body of the child process: run the bridge until SIGTERM/SIGINT or parent death."""
    bridge_cls = _bridge_class()
    bridge_cls.web_host = host
    bridge = bridge_cls(host=LOOPBACK, port=port)
    shown = LOOPBACK if host in ("0.0.0.0", "") else host
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url=http://{shown}:{bridge.fileserver_port}/static/", flush=True)
    signal.signal(signal.SIGTERM, lambda *_: bridge.ioloop.add_callback_from_signal(
        bridge.ioloop.stop))
    _watch_parent(parent, bridge.ioloop)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


@dataclass
class MeshcatServer:
    """Handle on a running child server: its URLs and process (``stop()`` kills it)."""

    host: str
    port: int
    web_url: str
    zmq_url: str
    process: subprocess.Popen = field(repr=False)

    def stop(self) -> None:
        """Kill the server process and wait for it (idempotent)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=3)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self.process.stdout is not None:
            self.process.stdout.close()

    def __enter__(self) -> "MeshcatServer":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_server(host: str = LOOPBACK, port: int | None = None) -> MeshcatServer:
    """Start a Meshcat server listening on ``host``:``port`` (port None: first free >= 7000)."""
    args = [sys.executable, "-u", "-m", "qm_pin.viewer.server", "--host", host,
            "--parent", str(os.getpid())]
    if port is not None:
        args += ["--port", str(port)]
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=log, start_new_session=True)
    try:
        zmq_url, web_url = _read_urls(proc, log, host, port)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    server = MeshcatServer(host=host, port=int(web_url.rsplit(":", 1)[1].split("/")[0]),
                           web_url=web_url, zmq_url=zmq_url, process=proc)
    atexit.register(server.stop)
    return server


def _read_urls(proc: subprocess.Popen, log, host: str, port: int | None
               ) -> tuple[str, str]:
    """zmq and web URLs printed by the child (ServerError with its last stderr line)."""
    urls: dict[str, str] = {}
    deadline = time.monotonic() + START_TIMEOUT
    while len(urls) < 2:
        line = proc.stdout.readline().decode("utf-8", "replace").strip()
        if "=" in line and line.split("=", 1)[0] in ("zmq_url", "web_url"):
            key, value = line.split("=", 1)
            urls[key] = value
        elif proc.poll() is not None or time.monotonic() > deadline:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            log.seek(0)
            err = log.read().decode("utf-8", "replace").strip().splitlines()
            reason = err[-1] if err else "no output"
            raise ServerError(f"the viewer server could not listen on {host}:"
                              f"{port if port is not None else 'any port'} ({reason})")
    return urls["zmq_url"], urls["web_url"]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="qm-pin's Meshcat server (one address)")
    parser.add_argument("--host", default=LOOPBACK)
    parser.add_argument("--port", type=int, default=None)
    parser.add_argument("--parent", type=int, default=0)
    args = parser.parse_args(argv)
    serve(args.host, args.port, args.parent)


if __name__ == "__main__":
    main()
