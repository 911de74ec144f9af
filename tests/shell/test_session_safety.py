"""Every way out of a shell session secures the swarm: an error no command expects, Ctrl-C while connecting, a
command cancelled while it waits for the mission it takes over from. Mock swarm, simulated time."""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Callable
from pathlib import Path

import pytest

from swarmctl.clock import now
from swarmctl.mission import MoveStep
from swarmctl.mission.replay import MissionRun, build_fleet
from swarmctl.shell import ListSource, Shell, run_session, shell_mission
from swarmctl.vehicles.base import FlightMode
from swarmctl.vehicles.mock import mock_swarm_for


class TypedSource:
    """A terminal typing ``lines``, each once its condition on the shell holds; afterwards the operator types
    nothing for ``idle_s`` (then Ctrl-D): a session that does not end by itself is seen as one that ran idle."""

    interactive = True

    def __init__(self, lines: list[tuple[str, Callable[[Shell], bool]]], idle_s: float = 600.0) -> None:
        self.lines = list(lines)
        self.idle_s = idle_s
        self.shell: Shell | None = None
        self.idle = False

    async def readline(self) -> str | None:
        if not self.lines:
            await asyncio.sleep(self.idle_s)
            self.idle = True
            return None
        line, ready = self.lines.pop(0)
        while self.shell is None or not ready(self.shell):
            await asyncio.sleep(0.05)
        return line + "\n"

    def label(self, number: int) -> str:
        return "error"

    def echo(self, number: int, line: str) -> str | None:
        return None


def flying(shell: Shell) -> bool:
    return shell.state == "flying"


def run_failing_session(run_sim, monkeypatch, error: BaseException, interactive: bool):
    original = MissionRun.execute

    async def execute(self, step):
        if step.kind == "formation":
            raise error
        return await original(self, step)

    monkeypatch.setattr(MissionRun, "execute", execute)
    out: list[str] = []
    holder: dict = {}
    lines = ["takeoff", "formation row", "wait settled", "land"]

    async def go() -> int:
        mission = shell_mission(3)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            holder.update(run=run, swarm=swarm)
            if interactive:
                source = TypedSource([(lines[0], lambda s: True), (lines[1], flying)])
                holder["source"] = source
                code = await run_session(run, source, out.append, handle_signals=False,
                                         on_shell=lambda s: setattr(source, "shell", s))
            else:
                code = await run_session(run, ListSource(lines), out.append, handle_signals=False)
            holder["states"] = [(v.state.armed, v.state.mode, v.telemetry.landed) for v in swarm.vehicles]
            return code

    code = run_sim(go())
    return code, out, holder


@pytest.mark.parametrize("interactive", [False, True], ids=["script", "terminal"])
@pytest.mark.parametrize(
    ("error", "named"), [(RuntimeError("wiring fault"), "RuntimeError: wiring fault"), (TimeoutError(), "TimeoutError")]
)
def test_an_unexpected_error_in_a_command_lands_every_vehicle_and_exits_1(
    run_sim, monkeypatch, error, named, interactive
):
    code, out, holder = run_failing_session(run_sim, monkeypatch, error, interactive)
    assert code == 1, out
    assert any(named in line for line in out), out
    run = holder["run"]
    summary = run.summary()
    assert summary["outcome"] == "aborted" and named in summary["error"]
    assert summary["all_landed"] is True
    for armed, mode, landed in holder["states"]:
        assert landed and not armed and mode is not FlightMode.OFFBOARD
    if interactive:
        assert not holder["source"].idle  # the session ended at the error, not when the operator went away


def test_an_unexpected_error_in_a_mission_a_script_runs_without_waiting_ends_the_session_at_once(
    run_sim, monkeypatch
):
    original = MissionRun.execute

    async def execute(self, step):
        if step.kind == "formation" and step.shape == "column":
            raise RuntimeError("wiring fault")
        return await original(self, step)

    monkeypatch.setattr(MissionRun, "execute", execute)
    out: list[str] = []
    fig12 = Path(__file__).resolve().parents[2] / "missions" / "fig12-wedge-to-column-repulsion.yaml"

    async def go() -> tuple[int, float, MissionRun]:
        mission = shell_mission(4)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            lines = ["takeoff", f"run {fig12} --no-wait", "sleep 300", "formation row"]
            code = await run_session(run, ListSource(lines), out.append, handle_signals=False)
            return code, now(), run

    code, ended, run = run_sim(go())
    assert code == 1, out
    assert ended < 100.0, f"the session ended at {ended:.0f} s: the script's sleep 300 was waited out"
    assert any("RuntimeError: wiring fault" in line for line in out), out
    assert not any("formation row" in line for line in out)  # no line read after the error
    assert run.summary()["all_landed"] is True


def test_ctrl_c_while_connecting_ends_the_session_at_once(run_sim):
    out: list[str] = []

    async def go() -> tuple[int, float]:
        mission = shell_mission(3)
        async with mock_swarm_for(mission) as swarm:
            swarm.vehicles[2].inject("never_connect")  # the connect would wait its whole timeout (30 s)
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            loop = asyncio.get_running_loop()
            started = now()
            loop.call_later(1.0, signal.raise_signal, signal.SIGINT)
            code = await run_session(run, ListSource(["takeoff"]), out.append, handle_signals=True)
            return code, now() - started

    code, elapsed = run_sim(go())
    assert code == 130, out
    assert elapsed < 3.0, f"the session ended {elapsed:.1f} s after Ctrl-C at 1 s"
    assert any("interrupted by SIGINT" in line for line in out), out


def test_a_second_ctrl_c_while_the_shell_secures_the_swarm_is_said_and_the_landing_goes_on(run_sim):
    out: list[str] = []

    async def go() -> tuple[int, MissionRun]:
        mission = shell_mission(3)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            loop = asyncio.get_running_loop()
            loop.call_later(10.0, signal.raise_signal, signal.SIGINT)  # flying: the session ends, the swarm lands
            loop.call_later(11.0, signal.raise_signal, signal.SIGINT)  # while it lands
            code = await run_session(run, ListSource(["takeoff", "formation row", "sleep 60"]), out.append,
                                     handle_signals=True)
            return code, run

    code, run = run_sim(go())
    assert code == 130, out
    texts = [e["text"] for e in run.fleet.log.events if e["kind"] == "interrupt"]
    assert any(t.startswith("SIGINT: the session is ending and the swarm is being secured") for t in texts), texts
    assert run.summary()["all_landed"] is True


def test_a_command_cancelled_while_waiting_for_the_mission_it_took_over_does_not_go_on(run_sim):
    async def go() -> tuple[bool, list[str], bool]:
        mission = shell_mission(3)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            shell = Shell(run, [].append, background=True)
            await run.start()

            async def slow_to_stop() -> None:  # a mission step that needs a moment to wind down
                try:
                    await asyncio.sleep(100.0)
                except asyncio.CancelledError:
                    await asyncio.sleep(2.0)
                    raise

            previous = asyncio.create_task(slow_to_stop())
            await asyncio.sleep(0.1)
            previous.cancel()
            move = asyncio.create_task(shell._step(MoveStep(1, ((10.0, 0.0),), 1.0), previous, text="move 10 0"))
            await asyncio.sleep(0.5)
            move.cancel()  # `abort` cancels the move while it still waits for the mission to stop
            await asyncio.sleep(3.0)
            commands = [e["text"] for e in run.fleet.log.events if e["kind"] == "command"]
            done = move.done()
            cancelled = done and move.cancelled()
            if not done:
                move.cancel()
            await asyncio.wait([move])
            await run.fleet.stop_loop()
            await run.fleet.each(lambda v: v.disconnect())
            return cancelled, commands, done

    cancelled, commands, done = run_sim(go())
    assert done and cancelled
    assert "move 10 0" not in commands


def test_a_formation_typed_while_the_swarm_is_secured_in_hold_is_refused(run_sim):
    # The safety policy holds every vehicle (uav3's telemetry froze); uav1 refuses HOLD, so securing keeps asking
    # while the loop still holds uav1, in offboard, at its station. A formation typed meanwhile must not replace
    # that station: it would fly uav1 to new slots.
    import numpy as np

    seen: dict[str, object] = {}

    def securing(shell: Shell) -> bool:
        if "injected" not in seen:
            shell.fleet.vehicles[0].inject("refuse", command="hold")
            shell.fleet.vehicles[2].inject("freeze_telemetry")
            seen["injected"] = now()
        if shell._securing and not shell.fleet.state.in_offboard:
            seen["at_typing"] = shell.fleet.vehicles[0].telemetry.position_ned
            seen["typed_at"] = now()
            return True
        return False

    def two_seconds_later(shell: Shell) -> bool:
        if now() < float(seen["typed_at"]) + 2.0:  # type: ignore[arg-type]
            return False
        seen["securing"] = shell._securing
        target = shell.fleet.target
        seen["station_kept"] = target is not None and target.fixed_positions is not None
        seen["later"] = shell.fleet.vehicles[0].telemetry.position_ned
        return True

    async def go() -> list[str]:
        mission = shell_mission(3)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            source = TypedSource([("takeoff", lambda s: True), ("formation row spacing 3", flying),
                                  ("formation column spacing 3", securing), ("status", two_seconds_later)], idle_s=1.0)
            out: list[str] = []
            await run_session(run, source, out.append, handle_signals=False, on_shell=lambda s: setattr(source, "shell", s))
            return out

    out = run_sim(go())
    assert seen.get("securing"), out  # the race was exercised: the secure was still under way
    assert any("busy: every vehicle is being told to hold" in line for line in out), out
    moved = float(np.linalg.norm(np.subtract(seen["later"], seen["at_typing"])))
    assert seen["station_kept"] and moved < 0.5, moved


def test_a_second_takeoff_is_not_ended_by_the_first_flights_failure(run_sim):
    out: list[str] = []
    seen: dict[str, bool] = {}

    def break_the_loop(shell: Shell) -> bool:
        if "broken" not in seen:
            seen["broken"] = True

            def fault(fleet: object) -> None:
                shell.fleet.on_tick = None
                raise RuntimeError("observer fault")

            shell.fleet.on_tick = fault
        return shell.state == "ground" and shell.flight.all_landed()

    async def go() -> None:
        mission = shell_mission(3)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            source = TypedSource([("takeoff", lambda s: True), ("formation row spacing 3", flying),
                                  ("takeoff", break_the_loop), ("status", flying)], idle_s=5.0)
            await run_session(run, source, out.append, handle_signals=False, on_shell=lambda s: setattr(source, "shell", s))

    run_sim(go())
    assert len([line for line in out if "observer fault" in line]) == 1, out
    assert any("swarm: flying" in line for line in out), out  # the second flight flew


def test_abort_is_refused_while_the_swarm_is_secured_in_hold(run_sim):
    # Two securings at once would fight over a vehicle: a hold asked again reaching one the abort lands.
    out: list[str] = []

    def holding(shell: Shell) -> bool:
        if not getattr(holding, "done", False):
            holding.done = True  # type: ignore[attr-defined]
            shell.fleet.vehicles[0].inject("refuse", command="hold", times=2)
            shell.fleet.vehicles[2].inject("freeze_telemetry")
        return shell.state == "holding"

    async def go() -> None:
        mission = shell_mission(3)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            source = TypedSource([("takeoff", lambda s: True), ("formation row spacing 3", flying),
                                  ("abort", holding)], idle_s=20.0)
            await run_session(run, source, out.append, handle_signals=False, on_shell=lambda s: setattr(source, "shell", s))

    run_sim(go())
    assert any("abort: busy: every vehicle is being told to hold" in line for line in out), out
    assert sum("secure" in line and "every vehicle" in line for line in out) <= 2, out


@pytest.mark.parametrize("interactive", [True, False])
def test_a_collision_in_the_climb_under_on_separation_hold_holds_every_vehicle_at_the_top(run_sim, interactive):
    """PX4 flies the climb: the breach is acted on at the top (not mid-climb by the shell's watch), every vehicle
    holds, and no formation is flown, in a terminal (the takeoff in the background) and in a script (inline)."""
    import dataclasses

    import numpy as np

    from swarmctl.safety import SafetyPolicy
    from swarmctl.vehicles.mock import MockSwarm, spawn_positions

    out: list[str] = []
    holder: dict = {}

    async def go() -> int:
        mission = shell_mission(3)
        mission = dataclasses.replace(mission, safety=SafetyPolicy(on_separation="hold"))
        spawn = spawn_positions(3, mission.spawn_layout, mission.spawn_spacing_m)
        spawn[2] = spawn[1] + np.array([0.0, 1.2, 0.0])  # apart enough to take off, close enough to be pushed
        async with MockSwarm(3, spawn=spawn, seed=1) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")

            async def push() -> None:  # into uav2, two seconds into the climb
                while not swarm.vehicles[2].telemetry.armed:
                    await asyncio.sleep(0.05)
                await asyncio.sleep(2.0)
                swarm.vehicles[2].inject("gust", velocity=(0.0, -2.0, 0.0), duration_s=1.0)

            pusher = asyncio.create_task(push())
            lines = ["takeoff", "formation row"]
            if interactive:  # the operator types takeoff, then nothing for 60 s (then Ctrl-D)
                source = TypedSource([(lines[0], lambda s: True)], idle_s=60.0)
                code = await run_session(run, source, out.append, handle_signals=False,
                                         on_shell=lambda s: setattr(source, "shell", s))
            else:
                code = await run_session(run, ListSource(lines), out.append, handle_signals=False)
            pusher.cancel()
            holder["run"] = run
            return code

    run_sim(go())
    text = "\n".join(out)
    events = [(e["kind"], e["text"]) for e in holder["run"].fleet.log.events]
    kinds = [k for k, _ in events]
    assert "collision" in kinds and "while climbing" in dict(events)["collision"], events
    # At the top: the takeoff was done before anything was secured, and nothing went into offboard after it.
    assert kinds.index("takeoff") < kinds.index("secure"), events
    assert "offboard" not in kinds, events
    assert "apart while climbing: holding every vehicle; hold every vehicle" in text, text
    assert "airborne:" not in text and "every vehicle holds at" not in text, text


def test_a_script_takeoff_during_which_the_watch_secured_the_swarm_flies_no_further(run_sim, monkeypatch):
    """The shell's watch secures the swarm (hold) while a script's takeoff waits: the takeoff is stopped, as a
    terminal's is, and does not go on into offboard with a loop the securing has stopped (the mock counts the Hold
    as its takeoff's end), nor is the swarm secured twice."""
    from swarmctl.errors import SafetyAbort
    from swarmctl.fleet.fleet import Fleet

    async def stop_in_the_climb(self) -> None:
        await asyncio.sleep(2.0)
        self.state.abort = SafetyAbort("stopped in the climb", "hold")  # as a fault the safety policy holds for
        await asyncio.sleep(3600.0)

    monkeypatch.setattr(Fleet, "_watch_climb", stop_in_the_climb)
    out: list[str] = []
    holder: dict = {}

    async def go() -> int:
        mission = shell_mission(3)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            code = await run_session(run, ListSource(["takeoff", "status"]), out.append, handle_signals=False)
            holder.update(run=run)
            return code

    run_sim(go())
    text = "\n".join(out)
    events = holder["run"].fleet.log.events
    kinds = [e["kind"] for e in events]
    assert "offboard" not in kinds, kinds
    # Secured once for the fault (hold), then landed by the end of the script, as any session ends.
    assert [e["text"] for e in events if e["kind"] == "secure"] == ["hold every vehicle", "land every vehicle"]
    assert kinds.index("end") < len(kinds) - 1 - kinds[::-1].index("secure"), kinds
    assert "airborne:" not in text and "takeoff:" not in text, text  # stopped, not failed on its own
    assert "safety: error: stopped in the climb; hold every vehicle" in text, text


def test_a_script_waiting_for_a_mission_the_watch_stops_reads_on_and_ends_with_its_own_code(run_sim):
    """A fault the shell's watch acts on while a script waits for a mission it runs: the mission and the wait
    are stopped, the swarm held, and the session ends by its script, not with the wait's cancellation."""
    from swarmctl.errors import SafetyAbort

    out: list[str] = []
    fig09 = Path(__file__).resolve().parents[2] / "missions" / "fig09-row-keeping.yaml"

    async def go() -> tuple[int, MissionRun]:
        mission = shell_mission(4)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")

            async def fault() -> None:
                while run.fleet.state.target is None or not run.fleet.state.in_offboard:
                    await asyncio.sleep(0.1)
                await asyncio.sleep(5.0)
                run.fleet.state.abort = SafetyAbort("stopped by the test", "hold")

            faulting = asyncio.create_task(fault())
            code = await run_session(run, ListSource(["takeoff", f"run {fig09}", "status"]), out.append,
                                     handle_signals=False)
            faulting.cancel()
            return code, run

    code, run = run_sim(go())
    text = "\n".join(out)
    assert isinstance(code, int), code
    assert "safety: error: stopped by the test; hold every vehicle" in text, text
    assert "swarm:3> status" in text and "swarm: held" in text, text  # the script read on once it was held
    assert run.summary()["all_landed"] is True  # and its end landed the swarm


def test_a_mission_a_script_waits_for_that_fails_on_its_own_is_secured_at_once(run_sim, monkeypatch):
    """The mission's own failure secures the swarm (it lands) before the script reads on: stopping the script's
    waiting `run` must not cut short the securing the mission does."""
    from swarmctl.errors import SwarmError

    original = MissionRun.execute

    async def execute(self, step):
        if step.kind == "hold":
            await asyncio.sleep(2.0)  # failing after an await: the waiting command has started
            raise SwarmError("boom in the mission")
        return await original(self, step)

    monkeypatch.setattr(MissionRun, "execute", execute)
    out: list[str] = []
    fig09 = Path(__file__).resolve().parents[2] / "missions" / "fig09-row-keeping.yaml"

    async def go() -> MissionRun:
        mission = shell_mission(4)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            await run_session(run, ListSource(["takeoff", f"run {fig09}", "status"]), out.append,
                              handle_signals=False)
            return run

    run = run_sim(go())
    text = "\n".join(out)
    assert "boom in the mission; land every vehicle" in text, text
    status = text.index("swarm:3> status")
    assert "swarm: ground" in text[status:], text  # landed by the mission's fault before the next line
    events = run.fleet.log.events
    ends = [k for k, e in enumerate(events) if e["kind"] == "end"]
    secured = [k for k, e in enumerate(events) if e["kind"] == "secured" and e["text"] == "land every vehicle"]
    assert secured and ends and secured[0] < ends[0], [(e["kind"], e["text"]) for e in events]


def test_a_script_reads_no_flying_command_while_an_abort_from_the_page_lands_the_swarm(run_sim, tmp_path):
    """`abort` from the web view while a script waits: the script's next line comes while the swarm lands and is
    refused (read from a file, the line is there at once)."""
    from swarmctl.shell.sources import ScriptSource

    out: list[str] = []
    script = tmp_path / "script.txt"
    script.write_text("takeoff\nformation row\nsleep 30\nformation column\n")

    async def go() -> MissionRun:
        mission = shell_mission(4)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            holder: dict = {}

            async def page() -> None:
                while "shell" not in holder or not run.fleet.settle.settled:
                    await asyncio.sleep(0.1)
                holder["shell"].run_line("abort", "view")

            pressing = asyncio.create_task(page())
            with script.open() as stream:
                await run_session(run, ScriptSource(stream), out.append, handle_signals=False,
                                  on_shell=lambda s: holder.setdefault("shell", s))
            pressing.cancel()
            return run

    run = run_sim(go())
    text = "\n".join(out)
    assert "abort: every vehicle lands now" in text, text
    assert "line 4: formation: busy: the swarm is landing" in text or "line 4: formation: not flying" in text, text
    assert not any(e["kind"] == "step" and "column" in e["text"] for e in run.fleet.log.events)
