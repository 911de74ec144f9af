"""The live web view: an aiohttp server that pushes the swarm's state over WebSocket and takes the shell's
commands from the page.

- **Decoupled from the loop.** One publisher task snapshots the flight a few times a second of wall time
  (:func:`~swarmctl.view.state.snapshot`, between ticks), serialises it once, and offers the text to every
  viewer. Each viewer has a queue of at most ``queue_frames`` frames that drops the oldest, and its own sender
  task: a slow, stalled or closed browser only loses frames, it never makes the loop (or another viewer) wait.
- **One command path.** ``POST /api/command`` carries one command line; it goes to
  :meth:`Shell.run_line <swarmctl.shell.session.Shell.run_line>`, the shell's own parser, checks and executor, so a
  command from the page makes the same mission steps and the same ``command`` events as one typed at the
  prompt. Only the commands the page offers are accepted (formation, spacing, heading, move, hold, land, abort).
- **Local and tokened.** It binds loopback unless told otherwise (:func:`check_bind`); the page, the WebSocket
  and every command need the per-run token (``?token=`` or the ``X-Swarmctl-Token`` header). Commands also need
  a JSON body, which a cross-site form cannot send. Nothing is loaded from the internet: the page, its CSS and
  its JS are package data.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import json
import logging
import secrets
import socket
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from typing import TYPE_CHECKING, Any, Self

from aiohttp import WSMsgType, web

from swarmctl.errors import ConfigError
from swarmctl.view.state import Trails, snapshot

if TYPE_CHECKING:
    import argparse

    from swarmctl.mission.replay import MissionRun
    from swarmctl.shell import Shell

__all__ = [
    "PAGE_COMMANDS",
    "ViewAddress",
    "ViewServer",
    "WatchSource",
    "attaching",
    "check_bind",
    "is_loopback",
    "parse_view_address",
    "start_view",
]

logger = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
PAGE_COMMANDS = ("formation", "spacing", "heading", "move", "hold", "land", "abort")
"""The shell commands the page may send (the rest stay at the prompt: quit, run, log, repulsion...)."""
MAX_LINE = 200


@dataclass(frozen=True)
class ViewAddress:
    host: str
    port: int


def parse_view_address(text: str | None) -> ViewAddress:
    """``HOST:PORT``, ``HOST``, ``:PORT`` or ``PORT`` (port 0 or none: a free one); ``[::1]:PORT`` for IPv6."""
    text = (text or "").strip()
    host, port_text = DEFAULT_HOST, "0"
    if text.startswith("["):
        end = text.find("]")
        if end < 0:
            raise ConfigError(f"--view {text}: unclosed '[' ; allowed: HOST:PORT, [IPv6]:PORT, PORT")
        host = text[1:end]
        rest = text[end + 1 :]
        if rest:
            if not rest.startswith(":"):
                raise ConfigError(f"--view {text}: allowed: HOST:PORT, [IPv6]:PORT, PORT")
            port_text = rest[1:]
    elif text.isdigit():
        port_text = text
    elif text.count(":") == 1:
        host_part, port_text = text.split(":")
        host = host_part or DEFAULT_HOST
    elif text:
        host = text
    try:
        port = int(port_text or "0")
    except ValueError:
        raise ConfigError(f"--view {text}: port {port_text!r} is not a number; allowed: HOST:PORT, PORT") from None
    if not 0 <= port <= 65535:
        raise ConfigError(f"--view {text}: port {port}: allowed 0..65535 (0: a free port)")
    return ViewAddress(host, port)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_bind(address: ViewAddress, public: bool) -> str | None:
    """Refuse a non-loopback bind without ``--view-public`` (ConfigError); return the warning to print if
    allowed, else None."""
    if is_loopback(address.host):
        return None
    if not public:
        raise ConfigError(
            f"--view {address.host}: not a loopback address; the view takes commands that fly the swarm, so "
            "binding it elsewhere needs --view-public (allowed without it: 127.0.0.1, ::1, localhost)"
        )
    return (
        f"warning: the view listens on {address.host}, reachable from other machines: anyone who has its URL "
        "(with the token) can command the swarm"
    )


class _Viewer:
    """One browser: the newest frames (older ones dropped) and a sender that never holds up anyone else."""

    def __init__(self, ws: web.WebSocketResponse, frames: int, send_timeout_s: float) -> None:
        self.ws = ws
        self.queue: deque[str] = deque(maxlen=frames)
        self.ready = asyncio.Event()
        self.dropped = 0
        self.sent = 0
        self.send_timeout_s = send_timeout_s

    def offer(self, frame: str) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1
        self.queue.append(frame)
        self.ready.set()

    async def send_forever(self) -> None:
        while not self.ws.closed:
            await self.ready.wait()
            self.ready.clear()
            while self.queue:
                frame = self.queue.popleft()
                async with asyncio.timeout(self.send_timeout_s):  # a viewer stuck this long is dropped
                    await self.ws.send_str(frame)
                self.sent += 1


class ViewServer:
    """Serves the page for one flight (``run``); ``attach(shell)`` lets the page command it."""

    def __init__(
        self,
        run: MissionRun,
        address: ViewAddress | None = None,
        *,
        token: str | None = None,
        rate_hz: float = 5.0,
        queue_frames: int = 2,
        send_timeout_s: float = 10.0,
    ) -> None:
        self.run = run
        self.address = address or ViewAddress(DEFAULT_HOST, 0)
        self.token = token or secrets.token_urlsafe(16)
        self.rate_hz = rate_hz
        self.queue_frames = queue_frames
        self.send_timeout_s = send_timeout_s
        self.shell: Shell | None = None
        self.viewers: set[_Viewer] = set()
        self.frames = 0
        self.dropped = 0
        """Frames dropped for viewers that have gone (each viewer counts its own while it is connected)."""
        self.cut_off = 0
        """Viewers cut off because a send was stuck for ``send_timeout_s``."""
        self.trails = Trails(len(run.fleet.vehicles))
        self.port = 0
        self._runner: web.AppRunner | None = None
        self._publisher: asyncio.Task[None] | None = None
        self._senders: set[asyncio.Task[None]] = set()

    def attach(self, shell: Shell) -> None:
        self.shell = shell

    @property
    def url(self) -> str:
        host = f"[{self.address.host}]" if ":" in self.address.host else self.address.host
        return f"http://{host}:{self.port}/?token={self.token}"

    # -- lifecycle ----------------------------------------------------------------------------------------

    async def start(self) -> str:
        app = web.Application(client_max_size=4096)
        static = resources.files("swarmctl.view") / "static"
        app.router.add_get("/", self._page)
        app.router.add_get("/ws", self._websocket)
        app.router.add_post("/api/command", self._command)
        app.router.add_static("/static/", str(static))
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False, shutdown_timeout=1.0)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.address.host, self.address.port)
        try:
            await site.start()
        except OSError as exc:
            await self._runner.cleanup()
            raise ConfigError(
                f"--view {self.address.host}:{self.address.port}: cannot listen there: {exc.strerror or exc}"
            ) from None
        self.port = int(self._runner.addresses[0][1])  # the port really bound (0 asks for a free one)
        self._publisher = asyncio.create_task(self._publish_forever(), name="view-publisher")
        return self.url

    async def close(self) -> None:
        tasks = [t for t in (self._publisher, *self._senders) if t is not None]
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        for viewer in list(self.viewers):
            with contextlib.suppress(Exception):
                async with asyncio.timeout(1.0):
                    await viewer.ws.close()
        if self._runner is not None:
            with contextlib.suppress(Exception):
                async with asyncio.timeout(3.0):
                    await self._runner.cleanup()

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # -- publishing -------------------------------------------------------------------------------------

    def frame(self) -> dict[str, Any]:
        """One snapshot of the flight (between ticks, on the loop)."""
        return snapshot(self.run, self.shell, self.trails)

    async def _publish_forever(self) -> None:
        period_wall = 1.0 / self.rate_hz
        last = -1e9
        while True:
            # Wake on the loop's clock (simulated or real), publish on the wall clock: a few frames a second
            # at any --speed.
            await asyncio.sleep(0.05)
            wall = time.monotonic()
            if wall - last < period_wall:
                continue
            last = wall
            try:
                state = self.frame()
                if not self.viewers:
                    continue
                text = json.dumps({"type": "state", **state}, separators=(",", ":"))
            except Exception:  # the view is best effort; the flight must never notice it
                logger.exception("view: could not snapshot the flight")
                continue
            self.frames += 1
            for viewer in list(self.viewers):
                viewer.offer(text)

    # -- HTTP ---------------------------------------------------------------------------------------------

    def _token_ok(self, request: web.Request) -> bool:
        given = request.headers.get("X-Swarmctl-Token") or request.query.get("token") or ""
        return hmac.compare_digest(given.encode(), self.token.encode())

    async def _page(self, request: web.Request) -> web.StreamResponse:
        if not self._token_ok(request):
            return web.Response(
                status=403, text="swarmctl view: open the URL swarmctl printed (it carries this run's token)\n"
            )
        html = (resources.files("swarmctl.view") / "static" / "index.html").read_text(encoding="utf-8")
        return web.Response(
            text=html, content_type="text/html",
            headers={"Cache-Control": "no-store", "Content-Security-Policy": _CSP, "Referrer-Policy": "no-referrer"},
        )

    async def _websocket(self, request: web.Request) -> web.StreamResponse:
        if not self._token_ok(request):
            return web.Response(status=403, text="bad or missing token\n")
        ws = web.WebSocketResponse(heartbeat=None, max_msg_size=4096)
        await ws.prepare(request)
        _small_buffers(request)
        viewer = _Viewer(ws, self.queue_frames, self.send_timeout_s)
        hello = {
            "type": "hello", "vehicles": [v.name for v in self.run.fleet.vehicles], "commands": list(PAGE_COMMANDS),
            "mission": self.run.mission.name, "commands_enabled": self.shell is not None,
        }
        await ws.send_str(json.dumps(hello))
        with contextlib.suppress(Exception):
            viewer.offer(json.dumps({"type": "state", **self.frame()}, separators=(",", ":")))
        self.viewers.add(viewer)
        sender = asyncio.create_task(viewer.send_forever(), name="view-sender")
        reader = asyncio.create_task(_read_until_closed(ws), name="view-reader")
        self._senders.update((sender, reader))
        try:
            # Ends when the page goes away (the reader sees the close) or a send fails or is stuck beyond
            # send_timeout_s (a browser that stopped reading): that viewer is cut off, nobody else waits.
            await asyncio.wait({sender, reader}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            self.viewers.discard(viewer)
            stuck = sender.done() and not sender.cancelled() and sender.exception() is not None
            for task in (sender, reader):
                task.cancel()
            await asyncio.gather(sender, reader, return_exceptions=True)
            self._senders.difference_update((sender, reader))
            self.dropped += viewer.dropped
            if stuck:
                self.cut_off += 1
                if request.transport is not None:
                    request.transport.abort()
        return ws

    async def _command(self, request: web.Request) -> web.StreamResponse:
        if not self._token_ok(request):
            return web.json_response({"ok": False, "error": "bad or missing token"}, status=403)
        if request.content_type != "application/json":
            return web.json_response({"ok": False, "error": "expected application/json"}, status=415)
        try:
            body = await request.json()
            line = str(body["line"]) if isinstance(body, dict) else ""
        except (ValueError, KeyError, TypeError):
            return web.json_response({"ok": False, "error": 'expected JSON {"line": "COMMAND ..."}'}, status=400)
        line = line.strip()
        word = line.split()[0].lower() if line.split() else ""
        if len(line) > MAX_LINE or "\n" in line or word not in PAGE_COMMANDS:
            return web.json_response(
                {"ok": False, "error": f"the page sends only: {', '.join(PAGE_COMMANDS)}"}, status=400
            )
        if self.shell is None:
            return web.json_response({"ok": False, "error": "not ready: the swarm is still connecting"}, status=409)
        error = self.shell.run_line(line, "view")
        if error is not None:
            return web.json_response({"ok": False, "error": error}, status=422)
        return web.json_response({"ok": True, "line": line})


SEND_BUFFER_BYTES = 32 * 1024


def _small_buffers(request: web.Request) -> None:
    """Keep only a few frames in flight per viewer (the kernel would otherwise hold megabytes of stale frames
    for a tab that stopped reading): past them, a stuck viewer's sender waits and its queue drops old frames."""
    transport = request.transport
    if transport is None:
        return
    with contextlib.suppress(OSError, AttributeError, NotImplementedError):
        sock = transport.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
        transport.set_write_buffer_limits(high=SEND_BUFFER_BYTES)


async def _read_until_closed(ws: web.WebSocketResponse) -> None:
    """The page sends nothing we need; reading notices its close at once."""
    async for message in ws:
        if message.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
            return


_CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; "
    "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)


class WatchSource:
    """``fly MISSION --view`` without a prompt: no lines, only the end of input, which comes when the mission
    has ended by itself, or, once the page took it over, when the swarm is back on the ground."""

    interactive = True  # commands (from the page) run in the background, as typed ones do

    def __init__(self, poll_s: float = 0.1) -> None:
        self.shell: Shell | None = None
        self.poll_s = poll_s

    def attach(self, shell: Shell) -> None:
        self.shell = shell

    async def readline(self) -> str | None:
        while True:
            await asyncio.sleep(self.poll_s)
            shell = self.shell
            if shell is None:
                continue
            if shell.fatal is not None:
                return None
            busy = any(not t.done() for t in shell._tasks)
            task = shell.mission_task
            if task is not None and task.done() and not busy:
                return None
            if task is None and shell.state == "ground" and not busy:
                return None

    def label(self, number: int) -> str:
        return "view"

    def echo(self, number: int, line: str) -> str | None:
        return None


def attaching(*targets: Any) -> Callable[[Shell], None]:
    """An ``on_shell`` callback that hands the session's shell to each target (a callable, or an object with
    ``attach``; None is skipped)."""

    def attach(shell: Shell) -> None:
        for target in targets:
            if target is None:
                continue
            (target.attach if hasattr(target, "attach") else target)(shell)

    return attach


async def start_view(args: argparse.Namespace, run: MissionRun, write: Callable[[str], None]) -> ViewServer | None:
    """The started view of ``run`` if ``args.view`` asks for one (its URL and any warning written), else None."""
    text = getattr(args, "view", None)
    if text is None:
        return None
    address = parse_view_address(text)
    warning = check_bind(address, bool(getattr(args, "view_public", False)))
    server = ViewServer(run, address)
    url = await server.start()
    if warning:
        write(warning)
    write(f"view: {url}")
    return server
