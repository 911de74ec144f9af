"""``python -m swarmctl.study.view_bench``: does the web view cost the control loop anything?

Flies the same mock mission twice in real time (N vehicles at RATE Hz): once without a view, once with the
view serving VIEWERS browsers-to-be from another process (all but one read every frame; the last one upgrades
to WebSocket and then never reads, like a frozen tab). Prints the loop's period p50/p99/max, overruns and
stalls for both, and what the viewers got. Figures of this machine at this moment, not assertions.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import subprocess
import sys
import time
from typing import Any

from swarmctl import clock
from swarmctl.argv import ArgumentParser, integer, positive_number, run_main

__all__ = ["main"]


async def _fly(n: int, rate_hz: float, hold_s: float, viewers: int, view_rate_hz: float) -> dict[str, Any]:
    from swarmctl.mission.replay import MissionRun, build_fleet, fly_mission
    from swarmctl.study.bench import mission_for
    from swarmctl.vehicles.mock import mock_swarm_for
    from swarmctl.view.server import ViewAddress, ViewServer

    mission = mission_for(n, rate_hz, hold_s)
    async with mock_swarm_for(mission) as swarm:
        run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
        view = None
        clients = None
        if viewers:
            view = ViewServer(run, ViewAddress("127.0.0.1", 0), rate_hz=view_rate_hz)
            await view.start()
            clients = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "swarmctl.study.view_bench", "--viewers-of", view.url, "--viewers", str(viewers),
                stdout=subprocess.PIPE,
            )
            async with asyncio.timeout(20):
                while len(view.viewers) < viewers:
                    await asyncio.sleep(0.05)
        started = time.perf_counter()
        try:
            code = await fly_mission(run, handle_signals=False)
        finally:
            wall = time.perf_counter() - started
            seen: dict[str, Any] = {}
            if view is not None:
                seen = {
                    "frames_published": view.frames,
                    "viewers_connected_at_end": len(view.viewers),
                    "viewers_cut_off": view.cut_off,
                    "frames_dropped": view.dropped + sum(v.dropped for v in view.viewers),
                    "frame_bytes": len(json.dumps({"type": "state", **view.frame()}, separators=(",", ":"))),
                    "per_viewer": [{"sent": v.sent, "dropped": v.dropped} for v in view.viewers],
                }
                await view.close()
            if clients is not None:
                clients.terminate()
                out, _ = await clients.communicate()
                if out:
                    seen["readers"] = json.loads(out.decode().strip().splitlines()[-1])
    loop: dict[str, Any] = run.fleet.stats.as_dict()
    periods = run.fleet.stats.periods_s
    return {
        "viewers": viewers, "code": code, "wall_s": round(wall, 1), "ticks": loop["ticks"],
        "period_p50_ms": loop["period_p50_ms"], "period_p99_ms": loop["period_p99_ms"],
        "period_max_ms": round(max(periods) * 1000, 2) if periods else None,
        "overruns": loop["overruns"], "stalls": loop["stalls"], "compute_p99_us": loop["compute_p99_us"],
        **seen,
    }


async def _viewers(url: str, count: int) -> None:
    """``count - 1`` viewers that read every frame and one that stops reading after the upgrade."""
    import aiohttp

    received = [0] * max(count - 1, 0)
    host_port = url.split("//")[1].split("/")[0]
    host, port = host_port.rsplit(":", 1)
    token = url.split("token=")[1]
    stalled = socket.socket()
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a small window: its buffers fill soon
    stalled.connect((host, int(port)))
    stalled.sendall(
        f"GET /ws?token={token} HTTP/1.1\r\nHost: {host_port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
    )  # ... and never reads again

    async def reader(k: int, session: aiohttp.ClientSession) -> None:
        async with session.ws_connect(f"{url.split('/?')[0]}/ws?token={token}", max_msg_size=0) as ws:
            async for _ in ws:
                received[k] += 1

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    import signal

    loop.add_signal_handler(signal.SIGTERM, stop.set)
    async with aiohttp.ClientSession() as session:
        tasks = [asyncio.create_task(reader(k, session)) for k in range(len(received))]
        await stop.wait()
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    stalled.close()
    print(json.dumps({"frames_received": received}), flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(
        prog="python -m swarmctl.study.view_bench",
        description="Does the web view cost the control loop anything? The same mock mission flown without and with viewers.",
    )
    parser.add_argument("--vehicles", type=integer(1, 1000), default=10, help="vehicles in the mission (default 10)")
    parser.add_argument("--rate", type=positive_number, default=20.0, help="control loop rate, Hz (default 20)")
    parser.add_argument("--hold", type=positive_number, default=10.0, help="seconds of each hold in the mission")
    parser.add_argument("--viewers", type=integer(1, 50), default=3,
                        help="viewers in the second flight (one stops reading)")
    parser.add_argument("--view-rate", type=positive_number, default=5.0, help="frames a second pushed to each viewer")
    parser.add_argument("--repeat", type=integer(1), default=1, help="fly each case this many times, alternating")
    parser.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    parser.add_argument("--viewers-of", metavar="URL", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.viewers_of:
        asyncio.run(_viewers(args.viewers_of, args.viewers))
        return 0
    rows = []
    for viewers in (0, args.viewers) * args.repeat:
        rows.append(clock.run(_fly(args.vehicles, args.rate, args.hold, viewers, args.view_rate), 1.0))
    print(f"mock swarm, N = {args.vehicles}, {args.rate:g} Hz, real time; view pushes {args.view_rate:g} frames/s")
    print(f"{'viewers':>8} {'ticks':>6} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'overruns':>8} {'stalls':>6}"
          f" {'compute p99 us':>14}")
    for r in rows:
        print(f"{r['viewers']:>8} {r['ticks']:>6} {r['period_p50_ms']:>7} {r['period_p99_ms']:>7} "
              f"{r['period_max_ms']:>7} {r['overruns']:>8} {r['stalls']:>6} {r['compute_p99_us']:>14}")
    for with_view in rows[1::2]:
        if "frames_published" not in with_view:
            continue
        print(
            f"view: {with_view['frames_published']} frames of {with_view['frame_bytes']} bytes published; "
            f"readers received {with_view.get('readers', {}).get('frames_received')}; at the end "
            f"{with_view['viewers_connected_at_end']} viewers connected, per viewer (sent, dropped): "
            f"{[(v['sent'], v['dropped']) for v in with_view['per_viewer']]}; {with_view['viewers_cut_off']} "
            f"cut off (stuck for 10 s), {with_view['frames_dropped']} frames dropped in all"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    run_main(main, "python -m swarmctl.study.view_bench")
