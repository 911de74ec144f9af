"""Plural commands at scale: bounded concurrency, retries for the failed only, results per vehicle, and one
short line at any N (each vehicle at most once). Fakes and the mock in simulated time; the MAVSDK request queue
without a network."""

from __future__ import annotations

import asyncio
import json
import re
import textwrap
from dataclasses import dataclass, field

import pytest

from swarmctl import clock
from swarmctl.cli import main
from swarmctl.errors import BackendError, CommandRefused, CommandTimeout, ConnectError, NoAnswer
from swarmctl.fleet.plural import VehicleResult, failure_text, names_text, run_each, secure_text
from swarmctl.mission.replay import build_fleet
from swarmctl.shell import shell_mission
from swarmctl.vehicles.base import EMPTY_TELEMETRY, AutopilotMessage, Telemetry
from swarmctl.vehicles.mavsdk import MavsdkSwarm, MavsdkTimeouts, px4_sitl_urls

NAMES = [f"uav{k + 1}" for k in range(100)]
UAV = re.compile(r"uav\d+")


def assert_each_name_at_most_once(text: str) -> None:
    names = UAV.findall(text)
    assert len(names) == len(set(names)), text


# -- the short text -----------------------------------------------------------------------------------------


def test_names_are_runs_cut_with_a_count_each_at_most_once() -> None:
    assert names_text(["uav1", "uav2"], NAMES) == "uav1, uav2"
    assert names_text(["uav1", "uav2", "uav3", "uav4"], NAMES) == "uav1-uav4"
    assert names_text(NAMES[2:97], NAMES) == "uav3-uav97 (95 vehicles)"
    assert names_text(["uav1", "uav2", "uav98", "uav99", "uav100"], NAMES) == "uav1, uav2, uav98-uav100"
    odd = NAMES[::2]  # 50 vehicles, no two next to each other
    assert names_text(odd, NAMES) == "uav1, uav3, uav5, uav7, uav9, uav11 and 44 more (50 vehicles)"
    assert names_text(["uav3", "uav1", "uav3"], NAMES) == "uav1, uav3"  # order of the fleet, once each
    # Without the fleet's order nothing is taken for a run.
    assert names_text(["uav1", "uav3", "uav5"]) == "uav1, uav3, uav5"


def test_the_line_of_the_measured_failure_is_short() -> None:
    timeout = [VehicleResult(n, NoAnswer("land: no answer (TIMEOUT)", n), 4, "land") for n in NAMES]
    text = failure_text("land", timeout, NAMES)
    assert text == "land failed after 4 attempts for all 100 vehicles: no answer (TIMEOUT)"
    mixed = [
        VehicleResult(n, None if k < 2 or k >= 97 else NoAnswer("land: no answer (TIMEOUT)", n), 1, "land")
        for k, n in enumerate(NAMES)
    ]
    assert secure_text("land", mixed, NAMES) == (
        "land sent to uav1, uav2, uav98-uav100; land failed for uav3-uav97 (95 vehicles): no answer (TIMEOUT)"
    )
    assert failure_text("land", mixed, NAMES).endswith("; ok: uav1, uav2, uav98-uav100")


def test_a_hundred_different_reasons_stay_one_short_line() -> None:
    results = [VehicleResult(n, CommandTimeout(f"takeoff to 5 m not done (height {k / 10:.1f} m)", n), 1, "takeoff")
               for k, n in enumerate(NAMES)]
    text = failure_text("takeoff", results, NAMES)
    assert len(text) < 400, text
    assert_each_name_at_most_once(text)
    assert "97 other reasons (see the flight log)" in text
    long = [VehicleResult("uav1", BackendError("x" * 5000, "uav1"), 1, "arm")]
    assert len(failure_text("arm", long, NAMES)) < 450  # one reason alone may say more (a fix), but not 5,000
    two = [*long, VehicleResult("uav2", BackendError("y" * 5000, "uav2"), 1, "arm")]
    assert len(failure_text("arm", two, NAMES)) < 300


def test_failures_alike_but_for_each_vehicles_own_particulars_are_one_group() -> None:
    # Each connect error names its own sysid and address: measured at N = 100 over MAVSDK, every reason differed
    # and the line said "97 other reasons". The particulars are in the log and the summary, not the grouping.
    results = [VehicleResult(n, ConnectError("not ready within 30 s: waited for a heartbeat", n,
                                             f"from sysid {k + 1} on udpin://0.0.0.0:{14540 + k}"), 1, "connect")
               for k, n in enumerate(NAMES)]
    text = failure_text("connect", results, NAMES)
    assert text == "connect failed for all 100 vehicles: not ready within 30 s: waited for a heartbeat"
    record = results[6].as_record(30.0)
    assert record["error"] == "uav7: not ready within 30 s: waited for a heartbeat (from sysid 7 on udpin://0.0.0.0:14546)"


# -- fakes ----------------------------------------------------------------------------------------------------


@dataclass
class Probe:
    """Counts commands in flight across fake vehicles."""

    active: int = 0
    most: int = 0
    calls: dict[str, int] = field(default_factory=dict)


class Fake:
    """A vehicle whose commands take ``delay_s`` and fail as ``failures`` says (a list of errors, one per call)."""

    def __init__(self, name: str, probe: Probe, concurrency: int | None = None, connected: bool = True) -> None:
        self.name = name
        self.probe = probe
        self.failures: list[BaseException] = []
        self.delay_s = 0.1
        self._connected = connected
        if concurrency is not None:
            self.command_concurrency = concurrency

    @property
    def telemetry(self) -> Telemetry:
        from dataclasses import replace

        return replace(EMPTY_TELEMETRY, connected=self._connected)

    async def _command(self) -> None:
        probe = self.probe
        probe.calls[self.name] = probe.calls.get(self.name, 0) + 1
        probe.active += 1
        probe.most = max(probe.most, probe.active)
        try:
            await asyncio.sleep(self.delay_s)
            if self.failures:
                raise self.failures.pop(0)
        finally:
            probe.active -= 1

    async def land(self) -> None:
        await self._command()

    async def hold(self) -> None:
        await self._command()

    async def arm(self) -> None:
        await self._command()

    async def connect(self, timeout_s: float) -> None: ...

    async def takeoff(self, altitude_m: float) -> None: ...

    async def start_offboard(self) -> None: ...

    async def stop_offboard(self) -> None: ...

    async def set_velocity_ned(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None: ...

    async def disconnect(self) -> None: ...

    def take_messages(self) -> list[AutopilotMessage]:
        return []


def fleet_of(fakes: list[Fake]):  # type: ignore[no-untyped-def]
    return build_fleet(shell_mission(len(fakes)), fakes)  # type: ignore[arg-type]


def test_a_plural_command_never_has_more_in_flight_than_the_backend_allows() -> None:
    probe = Probe()
    fakes = [Fake(n, probe, concurrency=7) for n in NAMES]

    async def go() -> list[VehicleResult]:
        fleet = fleet_of(fakes)
        assert fleet.command_limit == 7
        return await fleet.each_or_raise("land", lambda v: v.land())

    results = clock.run(go(), float("inf"))
    assert probe.most == 7  # bounded, and the bound was used
    assert probe.calls == {n: 1 for n in NAMES} and all(r.ok and r.attempts == 1 for r in results)


def test_a_backend_that_says_nothing_gets_the_default_bound_and_waits_are_unbounded() -> None:
    probe = Probe()
    fakes = [Fake(n, probe) for n in NAMES]

    async def go() -> tuple[int, int]:
        fleet = fleet_of(fakes)
        await fleet.each(lambda v: v.land())
        bounded, probe.most = probe.most, 0
        await fleet.each(lambda v: v.land(), bounded=False)  # a climb or a connect: a wait, not a command
        return bounded, probe.most

    bounded, unbounded = clock.run(go(), float("inf"))
    assert bounded == 32 and unbounded == 100


def test_links_that_are_up_go_first() -> None:
    probe = Probe()
    fakes = [Fake(n, probe, concurrency=2, connected=k >= 3) for k, n in enumerate(NAMES[:6])]
    order: list[str] = []

    async def land(v: Fake) -> None:
        order.append(v.name)
        await v.land()

    results = clock.run(run_each(land, fakes, 2, "land"), float("inf"))  # type: ignore[arg-type]
    assert order == ["uav4", "uav5", "uav6", "uav1", "uav2", "uav3"]
    assert [r.name for r in results] == NAMES[:6]  # results in the fleet's order


def test_only_the_vehicles_that_failed_are_asked_again() -> None:
    probe = Probe()
    fakes = [Fake(n, probe, concurrency=10) for n in NAMES[:20]]
    fakes[1].failures = [CommandRefused("land refused: BUSY", "uav2")] * 2
    fakes[4].failures = [NoAnswer("land: no answer (TIMEOUT)", "uav5")]

    async def go():  # type: ignore[no-untyped-def]
        fleet = fleet_of(fakes)
        results = await fleet.each_or_raise("land", lambda v: v.land(), retries=3)
        return fleet, results

    fleet, results = clock.run(go(), float("inf"))
    assert probe.calls["uav2"] == 3 and probe.calls["uav5"] == 2
    assert all(probe.calls[n] == 1 for n in NAMES[:20] if n not in ("uav2", "uav5"))
    attempts = {r.name: r.attempts for r in results}
    assert attempts["uav2"] == 3 and attempts["uav5"] == 2 and attempts["uav1"] == 1
    records = {r["vehicle"]: r for r in fleet.command_records}
    assert set(records) == {"uav2", "uav5"} and records["uav2"]["ok"] and records["uav2"]["attempts"] == 3
    retries = [e for e in fleet.log.events if e["kind"] == "retry"]
    assert len(retries) == 2 and retries[0]["vehicles"] == ["uav2", "uav5"]


class SlowToConnect(Fake):
    """Its connect waits out its whole timeout, unless it is stopped (``stopped`` then says so); ``broken``: it
    fails at once instead, as a device that is not there does."""

    broken = False
    stopped = False

    async def connect(self, timeout_s: float) -> None:
        if self.broken:
            await asyncio.sleep(0.2)
            raise ConnectError("cannot open serial device /dev/ttyUSB9: CONNECTION_ERROR", self.name)
        try:
            await asyncio.sleep(timeout_s)
        except asyncio.CancelledError:
            self.stopped = True
            raise
        raise ConnectError(f"not ready within {timeout_s:g} s: waited for a heartbeat", self.name)


def test_once_one_vehicle_cannot_connect_the_others_are_not_waited_for() -> None:
    fakes = [SlowToConnect(n, Probe(), connected=False) for n in NAMES[:6]]
    fakes[3].broken = True

    async def go() -> tuple[float, str]:
        fleet = fleet_of(fakes)
        with pytest.raises(ConnectError) as caught:
            await fleet.connect(30.0)
        return clock.now(), str(caught.value)

    t, text = clock.run(go(), float("inf"))
    assert t < 1.0  # not the 30 s the others would have waited
    assert all(f.stopped for k, f in enumerate(fakes) if k != 3)
    # the cause first, then the vehicles it cut short
    assert text == ("connect failed for uav4: cannot open serial device /dev/ttyUSB9: CONNECTION_ERROR; "
                    "uav1-uav3, uav5, uav6: not waited for once uav4 had failed")


def test_a_connect_cancelled_from_outside_stops_every_vehicle_and_is_no_vehicle_failure() -> None:
    fakes = [SlowToConnect(n, Probe(), connected=False) for n in NAMES[:4]]

    async def go() -> None:
        fleet = fleet_of(fakes)
        connecting = asyncio.ensure_future(fleet.connect(30.0))
        await asyncio.sleep(1.0)
        connecting.cancel()
        with pytest.raises(asyncio.CancelledError):
            await connecting
        assert fleet.command_records == []  # nothing recorded as a vehicle's failure

    clock.run(go(), float("inf"))
    assert all(f.stopped for f in fakes)


def test_no_answer_on_a_dead_link_or_a_failure_for_good_is_not_asked_again() -> None:
    probe = Probe()
    fakes = [Fake(n, probe, concurrency=10) for n in NAMES[:4]]
    fakes[0]._connected = False
    fakes[0].failures = [NoAnswer("land: no answer (TIMEOUT)", "uav1")] * 5
    fakes[2].failures = [CommandRefused("land refused: DENIED", "uav3")] * 5

    async def go() -> str:
        fleet = fleet_of(fakes)
        with pytest.raises(BackendError) as info:
            await fleet.each_or_raise("land", lambda v: v.land(), retries=3)
        return str(info.value)

    text = clock.run(go(), float("inf"))
    # uav1 cannot answer: the operation fails anyway, so nobody is asked again (all or nothing).
    assert probe.calls == {"uav1": 1, "uav2": 1, "uav3": 1, "uav4": 1}
    assert text == ("land failed for uav1: no answer (TIMEOUT); uav3: land refused: DENIED; ok: uav2, uav4")


# -- a 100-vehicle mock flight where no land is answered ----------------------------------------------------


def test_a_hundred_vehicles_whose_land_is_never_answered_end_with_one_short_line(tmp_path, capsys) -> None:
    # Every land goes unanswered six times (the land step asks four times; securing asks on until it lands).
    faults = "\n".join(
        f"  - {{at_s: 1, vehicle: {k}, kind: no_answer, command: land, times: 6}}" for k in range(1, 101)
    )
    path = tmp_path / "m100.yaml"
    path.write_text(textwrap.dedent("""\
        name: land-unanswered-100
        vehicles: 100
        altitude_m: 4
        spawn: {layout: grid, spacing_m: 3}
        faults:
        """) + faults + "\nsteps: [takeoff, {hold: {duration_s: 2}}, land]\n")
    code = main(["fly", str(path), "--speed", "max", "--no-preflight", "--summary", str(tmp_path / "s.json")])
    err = capsys.readouterr().err.splitlines()
    summary = json.loads((tmp_path / "s.json").read_text())
    assert code == 1
    final = err[-1]
    assert final == "error: land failed after 4 attempts for all 100 vehicles: no answer within 2 s", final
    assert summary["error"] == final.removeprefix("error: ")
    for line in err:
        if "injected no_answer" not in line:  # the mission's own hundred faults, one line each
            assert len(line) < 300, line
            assert_each_name_at_most_once(line)
    # The per-vehicle detail is in the summary: the land step (4 attempts), then securing until it landed.
    land = [r for r in summary["commands"] if r["command"] == "land"]
    step = land[:100]
    assert [r["vehicle"] for r in step] == NAMES
    assert all(not r["ok"] and r["attempts"] == 4 and "no answer within 2 s" in r["error"] for r in step)
    secured = land[100:]
    assert [r["vehicle"] for r in secured] == NAMES and all(r["ok"] and r["attempts"] == 3 for r in secured)
    assert summary["all_landed"]  # securing kept asking: every vehicle is down
    assert not any(e["kind"] == "command" for e in summary["events"])  # per-vehicle records are not events here


# -- MAVSDK: the swarm's request queue and its timeouts ---------------------------------------------------------


def test_mavsdk_timeouts_are_sized_for_the_swarm() -> None:
    small = MavsdkSwarm(px4_sitl_urls(4)).timeouts
    assert small == MavsdkTimeouts()  # up to 10 vehicles: MAVSDK's own 0.5 s per send, our 5 s
    big = MavsdkSwarm(px4_sitl_urls(100)).timeouts
    assert big.command_attempt_s == pytest.approx(2.3)
    assert big.command_s == pytest.approx(4 * 2.3 + 1.0)  # all of MAVSDK's sends fit in our bound
    assert big.mode_confirm_s == pytest.approx(3.0 + 1.8)  # a mode shows as much later as an answer comes
    given = MavsdkTimeouts(command_s=0.5)
    assert MavsdkSwarm(px4_sitl_urls(100), timeouts=given).timeouts is given


async def test_mavsdk_requests_wait_their_turn_and_their_bound_starts_when_let_in() -> None:
    swarm = MavsdkSwarm(px4_sitl_urls(9), command_concurrency=3, timeouts=MavsdkTimeouts(command_s=0.3))
    assert all(v.command_concurrency == 3 for v in swarm.vehicles)
    active = most = 0

    async def call() -> None:
        nonlocal active, most
        active += 1
        most = max(most, active)
        await asyncio.sleep(0.2)
        active -= 1

    async def setpoint() -> float:
        started = asyncio.get_running_loop().time()
        await swarm.vehicles[0]._request("velocity setpoint", lambda: asyncio.sleep(0), 0.3, queued=False)
        return asyncio.get_running_loop().time() - started

    # Nine commands of 0.2 s, three at a time: 0.6 s in all, twice the 0.3 s bound, yet none times out.
    commands = asyncio.gather(*(v._request("land", call) for v in swarm.vehicles))
    await asyncio.sleep(0.05)
    took = await setpoint()  # every slot is taken: a setpoint still goes at once
    await commands
    assert most == 3
    assert took < 0.1


async def test_mavsdk_vehicles_waiting_to_be_discovered_share_one_poll_of_the_core() -> None:
    # Each of N vehicles polling the core on its own was N x N calls into it every 0.1 s while connecting.
    class System:
        def __init__(self, sysid: int) -> None:
            self.sysid = sysid

        async def has_autopilot(self) -> bool:
            return True

        async def get_system_id(self) -> int:
            return self.sysid

    class Core:
        polls = 0

        async def get_systems(self) -> list[System]:
            Core.polls += 1
            await asyncio.sleep(0.01)
            # the systems appear one poll after another, as heartbeats arrive
            return [System(k + 1) for k in range(min(50, Core.polls * 10))]

    swarm = MavsdkSwarm(px4_sitl_urls(50), timeouts=MavsdkTimeouts(poll_s=0.05))
    found = await asyncio.wait_for(
        asyncio.gather(*(v._discover(Core()) for v in swarm.vehicles)), 10.0  # type: ignore[arg-type]
    )
    assert [s.sysid for s in found] == list(range(1, 51))
    assert Core.polls <= 10, Core.polls  # about five polls for the swarm, not fifty a round


def test_connect_progress_stays_one_short_line_at_100_vehicles() -> None:
    from swarmctl.outputs import connect_reporter

    out: list[str] = []
    connect_reporter(out.append, "mavsdk", px4_sitl_urls(100))(["uav2", "uav1", "uav50"], [
        n for n in NAMES if n not in ("uav1", "uav2", "uav50")])
    assert out == ["3/100 connected; waiting for uav3-uav49, uav51-uav100 (97 vehicles)"]
