"""The view's server: the token, the loopback rule, the shell's command path, viewers that stop reading."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import aiohttp
import pytest

from swarmctl import clock
from swarmctl.errors import ConfigError
from swarmctl.mission.replay import MissionRun, build_fleet
from swarmctl.shell import CommandError, ListSource, parse_command, run_session, shell_mission
from swarmctl.vehicles.mock import mock_swarm_for
from swarmctl.view.server import ViewAddress, ViewServer, attaching, check_bind, parse_view_address

ROOT = Path(__file__).resolve().parents[2]


def fly_with_view(
    lines: list[str], client: Callable[[ViewServer, MissionRun], Awaitable[Any]], speed: float = 20.0
) -> tuple[int, list[str], MissionRun, Any]:
    """A scripted shell session on 4 mock vehicles with a view; ``client`` talks to it meanwhile."""
    out: list[str] = []
    holder: list[Any] = []

    async def go() -> int:
        mission = shell_mission(4)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            view = ViewServer(run, ViewAddress("127.0.0.1", 0))
            await view.start()
            try:
                talking = asyncio.create_task(client(view, run))
                code = await run_session(run, ListSource(lines), out.append, handle_signals=False,
                                         on_shell=attaching(view))
                holder.extend([run, await talking])
            finally:
                await view.close()
            return code

    code = clock.run(go(), speed)
    return code, out, holder[0], holder[1]


async def until(condition: Callable[[], bool], timeout_s: float = 60.0) -> None:
    async with asyncio.timeout(timeout_s):
        while not condition():
            await asyncio.sleep(0.05)


def base(view: ViewServer) -> str:
    return f"http://127.0.0.1:{view.port}"


async def post(session: aiohttp.ClientSession, view: ViewServer, line: str, token: str | None) -> tuple[int, dict]:
    headers = {} if token is None else {"X-Swarmctl-Token": token}
    async with session.post(f"{base(view)}/api/command", json={"line": line}, headers=headers) as res:
        return res.status, await res.json()


def test_commands_need_the_token_and_take_the_shells_path() -> None:
    async def client(view: ViewServer, run: MissionRun) -> dict[str, Any]:
        results: dict[str, Any] = {}
        async with aiohttp.ClientSession() as session:
            await until(lambda: view.shell is not None and view.shell.state == "flying")
            steps_before = len(run.steps)
            results["none"] = await post(session, view, "formation column spacing 4", None)
            results["wrong"] = await post(session, view, "formation column spacing 4", view.token[:-1] + "x")
            async with session.get(f"{base(view)}/?token=nope") as res:
                results["page_wrong"] = res.status
            async with session.get(f"{base(view)}/?token={view.token}") as res:
                results["page"] = (res.status, "swarmctl" in await res.text())
            with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                await session.ws_connect(f"{base(view)}/ws")
            results["ws_none"] = refused.value.status
            results["steps_after_refused"] = len(run.steps) - steps_before
            results["quit"] = await post(session, view, "quit", view.token)
            results["typo"] = await post(session, view, "formation wege", view.token)
            results["spacing"] = await post(session, view, "formation row spacing 0.5", view.token)
            results["ok"] = await post(session, view, "formation column spacing 4", view.token)
            async with session.ws_connect(f"{base(view)}/ws?token={view.token}") as ws:
                hello = json.loads((await ws.receive()).data)
                state = json.loads((await ws.receive()).data)
            results["hello"], results["state"] = hello, state
        return results

    code, out, run, r = fly_with_view(["takeoff", "sleep 20", "land"], client)
    assert code == 0, out
    assert r["none"][0] == 403 and r["wrong"][0] == 403 and r["page_wrong"] == 403 and r["ws_none"] == 403
    assert r["steps_after_refused"] == 0  # nothing refused reached the shell
    assert r["page"] == (200, True)
    assert r["quit"][0] == 400  # the page sends only its own commands
    # a mistake is the shell's own message, word for word
    with pytest.raises(CommandError) as typo:
        parse_command("formation wege")
    assert r["typo"] == (422, {"ok": False, "error": str(typo.value)})
    assert r["spacing"][0] == 422 and "collision distance" in r["spacing"][1]["error"]
    assert r["ok"] == (200, {"ok": True, "line": "formation column spacing 4"})
    assert r["hello"]["type"] == "hello" and r["hello"]["vehicles"] == ["uav1", "uav2", "uav3", "uav4"]
    assert r["state"]["type"] == "state" and len(r["state"]["vehicles"]) == 4
    assert any(line.startswith("view: formation: 'wege' is not a formation") for line in out)
    # one step and one command event, exactly as a typed `formation column spacing 4` makes
    kinds = [s.kind for s in run.steps]
    assert kinds == ["takeoff", "formation", "land"], kinds  # (sleep is no step); nothing refused made one
    commands = [e["text"] for e in run.fleet.log.events if e["kind"] == "command"]
    assert "formation column spacing 4 heading 0 assign optimal" in commands

    typed: list[str] = []

    async def typed_session() -> list[str]:
        mission = shell_mission(4)
        async with mock_swarm_for(mission) as swarm:
            run2 = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            await run_session(run2, ListSource(["takeoff", "formation column spacing 4", "land"]), typed.append,
                              handle_signals=False)
            return [e["text"] for e in run2.fleet.log.events if e["kind"] == "command"]

    typed_commands = clock.run(typed_session(), float("inf"))
    assert typed_commands[1] == "formation column spacing 4 heading 0 assign optimal"
    page_step = next(s for s in run.steps if s.formation == "column" and s.kind == "formation")
    assert page_step.name.endswith("column formation, spacing 4 m, heading 0 deg, optimal assignment")


def test_a_viewer_that_stops_reading_loses_frames_not_ticks() -> None:
    """One raw socket upgrades to WebSocket and never reads; another viewer still gets fresh frames."""

    async def client(view: ViewServer, run: MissionRun) -> dict[str, Any]:
        key = "dGhlIHNhbXBsZSBub25jZQ=="
        reader, writer = await asyncio.open_connection("127.0.0.1", view.port)
        writer.transport.set_write_buffer_limits(0)
        sock = writer.get_extra_info("socket")
        import socket

        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        writer.write(
            f"GET /ws?token={view.token} HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
        )
        await writer.drain()
        reader._transport.pause_reading()  # type: ignore[attr-defined]  # stop reading: the kernel buffer fills
        frames_seen = []
        async with (
            aiohttp.ClientSession() as session,
            session.ws_connect(f"{base(view)}/ws?token={view.token}") as ws,
        ):
            await until(lambda: view.shell is not None and view.shell.state == "flying")
            started = time.monotonic()  # frames buffered during the takeoff are read first
            async with asyncio.timeout(30):
                while time.monotonic() - started < 4.0:
                    msg = json.loads((await ws.receive()).data)
                    if msg["type"] == "state":
                        frames_seen.append(msg["loop"]["ticks"])
        stalled = [v for v in view.viewers]
        writer.close()
        return {"frames": frames_seen, "viewers": len(stalled),
                "dropped": max((v.dropped for v in stalled), default=0)}

    code, out, run, r = fly_with_view(["takeoff", "formation wedge", "sleep 20", "land"], client, speed=2.0)
    assert code == 0, out
    ticks = r["frames"]
    assert ticks == sorted(ticks) and ticks[-1] > ticks[0] + 20  # the reading viewer sees the flight go on
    assert r["viewers"] == 1  # the stalled one is still connected (its frames queue in the kernel, then drop)
    loop = run.summary()["loop"]
    assert loop["overruns"] == 0 and loop["stalls"] == 0


def test_a_stuck_viewer_keeps_only_the_newest_frames_and_is_cut_off() -> None:
    from swarmctl.view.server import _Viewer

    class StuckSocket:
        closed = False

        def __init__(self) -> None:
            self.sent: list[str] = []

        async def send_str(self, text: str) -> None:
            self.sent.append(text)
            await asyncio.Event().wait()  # never returns: the browser stopped reading

    async def go() -> tuple[StuckSocket, Any, BaseException | None, float]:
        ws = StuckSocket()
        viewer = _Viewer(ws, frames=2, send_timeout_s=5.0)  # type: ignore[arg-type]
        sender = asyncio.create_task(viewer.send_forever())
        viewer.offer("frame 0")
        await asyncio.sleep(0)  # the sender takes frame 0 and blocks in send_str
        started = clock.now()
        for k in range(1, 11):
            viewer.offer(f"frame {k}")  # returns at once: the publisher never waits for a viewer
        offered_in = clock.now() - started
        error: BaseException | None = None
        try:
            await sender
        except BaseException as exc:  # noqa: BLE001
            error = exc
        return ws, viewer, error, offered_in

    ws, viewer, error, offered_in = clock.run(go(), float("inf"))
    assert offered_in == 0.0
    assert ws.sent == ["frame 0"]
    assert list(viewer.queue) == ["frame 9", "frame 10"] and viewer.dropped == 8
    assert isinstance(error, TimeoutError)  # after send_timeout_s the server cuts it off


@pytest.mark.parametrize(
    ("text", "host", "port"),
    [(None, "127.0.0.1", 0), ("8765", "127.0.0.1", 8765), (":8765", "127.0.0.1", 8765),
     ("0.0.0.0:80", "0.0.0.0", 80), ("[::1]:9000", "::1", 9000), ("localhost", "localhost", 0)],
)
def test_view_address(text: str | None, host: str, port: int) -> None:
    assert parse_view_address(text) == ViewAddress(host, port)


def test_loopback_rule() -> None:
    assert check_bind(ViewAddress("127.0.0.1", 0), public=False) is None
    assert check_bind(ViewAddress("::1", 0), public=False) is None
    with pytest.raises(ConfigError, match="--view-public"):
        check_bind(ViewAddress("0.0.0.0", 0), public=False)
    with pytest.raises(ConfigError, match="--view-public"):
        check_bind(ViewAddress("192.168.1.5", 0), public=False)
    warning = check_bind(ViewAddress("0.0.0.0", 0), public=True)
    assert warning is not None and warning.startswith("warning:")
    with pytest.raises(ConfigError):
        parse_view_address("host:port")


def _swarmctl(*args: str, stdin: str = "") -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarmctl", *args], input=stdin, capture_output=True, text=True, timeout=120,
        cwd=ROOT, check=False,
    )


@pytest.mark.parametrize("command", [["shell"], ["fly", "missions/fig09-row-keeping.yaml"]])
def test_non_loopback_bind_without_the_flag_is_refused(command: list[str]) -> None:
    done = _swarmctl(*command, "--view", "0.0.0.0:0", "--speed", "max")
    assert done.returncode == 2
    assert done.stdout == ""
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--view-public" in lines[0], done.stderr


def test_public_bind_with_the_flag_warns_and_serves() -> None:
    done = _swarmctl("shell", "--view", "0.0.0.0:0", "--view-public", "--speed", "max", stdin="status\n")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "warning: the view listens on 0.0.0.0" in done.stdout
    assert "view: http://0.0.0.0:" in done.stdout


def test_fly_with_a_view_flies_the_mission_to_its_end(tmp_path: Path) -> None:
    summary = tmp_path / "s.json"
    done = _swarmctl("fly", "missions/fig10-triangle-to-wedge.yaml", "--view", "--speed", "max",
                     "--summary", str(summary))
    assert done.returncode == 0, done.stdout + done.stderr
    assert "view: http://127.0.0.1:" in done.stdout
    data = json.loads(summary.read_text())
    assert data["outcome"] == "completed" and data["all_landed"]
    assert [s["formation"] for s in data["steps"] if s["kind"] == "formation"] == ["triangle", "wedge"]


def test_fly_view_taken_over_from_the_page_ends_when_the_page_lands() -> None:
    """``fly --view``: the page's hold takes the mission over; the flight goes on until the page lands it."""
    from swarmctl.mission import load_mission
    from swarmctl.view.server import WatchSource

    mission = load_mission(ROOT / "missions" / "tour.yaml")
    replies: list[tuple[int, dict]] = []
    out: list[str] = []
    times: dict[str, float] = {}

    async def go() -> tuple[int, MissionRun]:
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            view = ViewServer(run, ViewAddress("127.0.0.1", 0))
            await view.start()
            source = WatchSource()

            async def page() -> None:
                async with aiohttp.ClientSession() as session:
                    await until(lambda: view.shell is not None and view.shell.state == "flying"
                                and run.fleet.target is not None and run.fleet.target.shape != "hold")
                    replies.append(await post(session, view, "hold", view.token))
                    times["hold"] = clock.now()
                    await asyncio.sleep(5.0)  # taken over: the flight waits for the page, it does not end
                    times["still_flying"] = float(view.shell.state == "flying")
                    replies.append(await post(session, view, "land", view.token))

            talking = asyncio.create_task(page())
            try:
                code = await run_session(run, source, out.append, mission=mission, handle_signals=False,
                                         on_shell=attaching(source, view))
                await talking
            finally:
                await view.close()
            return code, run

    code, run = clock.run(go(), 20.0)
    assert code == 0, out
    assert [r[0] for r in replies] == [200, 200], replies
    assert times["still_flying"] == 1.0
    assert any(line.startswith("taking over: mission tour stopped at step") for line in out), out
    summary = run.summary()
    # a mission taken over from the page is reported as such, as one taken over at the prompt is
    assert summary["all_landed"] and summary["outcome"] == "taken over"
    assert summary["steps"][-1]["kind"] == "land"
