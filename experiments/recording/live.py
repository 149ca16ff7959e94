"""The live viewer: a meshcat server on 127.0.0.1 that shows runs in a browser."""

from __future__ import annotations

import atexit
import contextlib
import io
import logging
import select
import socket
import subprocess
import sys
import tempfile
import time
from typing import TYPE_CHECKING, Any

from uagrasp.errors import InputError
from uagrasp.experiments.recording.beliefs import belief_meshes
from uagrasp.experiments.recording.scene import _meshcat, draw_episode, draw_scene
from uagrasp.experiments.recording.timeline import Timeline, build_timeline

if TYPE_CHECKING:
    from uagrasp.experiments.loop import Episode
    from uagrasp.robot.model import Robot

log = logging.getLogger("uagrasp.experiments.recording")  # one logger for the package

# meshcat 0.3.2's bridge binds its zmq socket to ``host`` but its web server (tornado's
# Application.listen) to every interface, whatever ``host`` says: listen() is made to bind
# 127.0.0.1 only, so that nothing of the viewer is reachable from another machine.
_SERVER = (
    "import sys\n"
    "import tornado.web\n"
    "_listen = tornado.web.Application.listen\n"
    "def _loopback_listen(self, port, address='127.0.0.1', **kwargs):\n"
    "    return _listen(self, port, address='127.0.0.1', **kwargs)\n"
    "tornado.web.Application.listen = _loopback_listen\n"
    "from meshcat.servers.zmqserver import ZMQWebSocketBridge\n"
    "bridge = ZMQWebSocketBridge(zmq_url=sys.argv[1], host='127.0.0.1', port=int(sys.argv[2]))\n"
    "print('zmq_url=' + bridge.zmq_url, flush=True)\n"
    "print('web_url=' + bridge.web_url, flush=True)\n"
    "bridge.run()\n"
)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _check_port(port: int, what: str) -> None:
    if not (isinstance(port, int) and 0 < port < 65536):
        raise InputError(f"viewer {what} port {port!r}: expected an integer in 1..65535")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as tornado and zmq bind
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise InputError(f"viewer {what} port {port} on 127.0.0.1 is in use or not "
                             f"available ({exc.strerror or exc}); choose another port") from None


class LiveViewer:
    """A meshcat server on 127.0.0.1 showing runs live in a browser (open ``url``).

    Args:
        port: the web page's port (meshcat's default 7000; 0: any free port).
        zmq_port: the command socket's port (None or 0: any free port).
        timeout: seconds to wait for the server to start, and for each command.

    Use as a context manager; the server (a child process) stops on exit. A port in use
    raises InputError naming it, when the viewer is created: before the run, which is
    therefore never lost to the viewer.
    """

    def __init__(self, port: int = 7000, zmq_port: int | None = None, timeout: float = 20.0):
        self.port = _free_port() if port == 0 else port
        self.zmq_port = zmq_port if zmq_port else _free_port()
        _check_port(self.port, "web")
        _check_port(self.zmq_port, "zmq")
        self.timeout = float(timeout)
        self._proc: subprocess.Popen[bytes] | None = None
        self._stderr: Any = None
        self.vis: Any = None
        self.url = f"http://127.0.0.1:{self.port}/static/"

    def start(self) -> LiveViewer:
        """Start the server and connect (idempotent)."""
        if self._proc is not None:
            return self
        import zmq

        meshcat = _meshcat()
        _check_port(self.port, "web")
        _check_port(self.zmq_port, "zmq")
        zmq_url = f"tcp://127.0.0.1:{self.zmq_port}"
        command = [sys.executable, "-u", "-c", _SERVER, zmq_url, str(self.port)]
        # stderr to a file: the server logs every browser connection there, and a full pipe
        # would block it. stdout unbuffered: two lines are read with select().
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - closed by close()
        self._proc = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=self._stderr, start_new_session=True, bufsize=0)
        try:
            lines = self._read_lines(2)
            self.url = lines[1].split("=", 1)[1]
            window_out = io.StringIO()
            with contextlib.redirect_stdout(window_out):  # ViewerWindow prints the URL
                window = meshcat.visualizer.ViewerWindow(zmq_url=zmq_url, start_server=False,
                                                         server_args=[])
            window.zmq_socket.setsockopt(zmq.RCVTIMEO, int(self.timeout * 1000))
            window.zmq_socket.setsockopt(zmq.LINGER, 0)
            self.vis = meshcat.Visualizer(window=window)
        except BaseException:
            self.close()
            raise
        atexit.register(self.close)  # never leave the server behind, even on an error
        log.info("live viewer at %s", self.url)
        return self

    @property
    def server_pid(self) -> int | None:
        """The pid of the meshcat server process (None when stopped)."""
        return self._proc.pid if self._proc is not None else None

    def _read_lines(self, n: int) -> list[str]:
        assert self._proc is not None and self._proc.stdout is not None
        lines: list[str] = []
        deadline = time.monotonic() + self.timeout
        while len(lines) < n:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([self._proc.stdout], [], [], max(0.0, left))
            line = self._proc.stdout.readline().decode("utf-8", "replace").strip() if ready else ""
            if line.startswith(("zmq_url=", "web_url=")):
                lines.append(line)
            elif self._proc.poll() is not None or left <= 0:
                self._stderr.seek(0)
                err = self._stderr.read().decode("utf-8", "replace")
                if "in use" in err or "EADDRINUSE" in err or "Errno 98" in err:
                    raise InputError(f"viewer port {self.port} or {self.zmq_port} on 127.0.0.1 is "
                                     "in use; choose another port")
                raise RuntimeError(f"the meshcat server did not start within {self.timeout} s: "
                                   f"{err.strip()[-500:]}")
        return lines

    def show_scene(self, scene: Any, robot: Robot) -> None:
        """Show a scene (table, truth, initial observation, robot at home), e.g. before a run."""
        if self._proc is None:
            self.start()
        draw_scene(self.vis, scene, robot)

    def show_episode(self, episode: Episode, robot: Robot, *,
                     belief_resolution: int | None = None) -> Timeline:
        """Replace the scene by a run (as in :func:`record_episode`) and play it."""
        if self._proc is None:
            self.start()
        timeline = build_timeline(episode, robot)
        beliefs = belief_meshes(episode, belief_resolution)
        return draw_episode(self.vis, episode, robot, timeline, beliefs)

    def close(self) -> None:
        """Stop the server (only the child process this viewer started). Idempotent."""
        atexit.unregister(self.close)
        if self.vis is not None:
            with contextlib.suppress(Exception):
                self.vis.window.zmq_socket.close(linger=0)
            self.vis = None
        proc, self._proc = self._proc, None
        if proc is not None:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None

    def __enter__(self) -> LiveViewer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "running" if self._proc is not None else "stopped"
        return f"LiveViewer({self.url!r}, zmq port {self.zmq_port}, {state})"
