"""Shell command parsing: every command, and every error message, without a swarm."""

from __future__ import annotations

import pytest

from swarmctl.control.formation import SHAPES
from swarmctl.shell import (
    COMMANDS,
    Abort,
    Altitude,
    Avoidance,
    CommandError,
    Formation,
    Heading,
    Help,
    Hold,
    Land,
    Log,
    Move,
    Pause,
    Quit,
    Repulsion,
    Resume,
    RunMission,
    Sleep,
    Spacing,
    Status,
    Takeoff,
    WaitMission,
    WaitSettled,
    completions,
    help_text,
    parse_command,
)

VALID = [
    ("takeoff", Takeoff()),
    ("takeoff 8", Takeoff(8.0)),
    ("TAKEOFF 2.5", Takeoff(2.5)),
    ("formation wedge", Formation("wedge")),
    ("formation column assign optimal", Formation("column", assignment="optimal")),
    ("formation row spacing 4 heading 90 assign fixed", Formation("row", 4.0, 90.0, "fixed")),
    ("formation grid heading -45 spacing 2.5", Formation("grid", 2.5, -45.0)),
    ("spacing 3.5", Spacing(3.5)),
    ("heading 270", Heading(270.0)),
    ("heading -360", Heading(-360.0)),
    ("move 10 0", Move(10.0, 0.0)),
    ("move -5 7.5 speed 2", Move(-5.0, 7.5, 2.0)),
    ("altitude 12", Altitude(12.0)),
    ("avoidance paper", Avoidance("paper")),
    ("avoidance planned", Avoidance("planned")),
    ("repulsion on", Repulsion(enabled=True)),
    ("repulsion off", Repulsion(enabled=False)),
    ("repulsion gain 2", Repulsion(gain=2.0)),
    ("repulsion safe 1.8", Repulsion(safe_distance_m=1.8)),
    ("hold", Hold()),
    ("land", Land()),
    ("abort", Abort()),
    ("status", Status()),
    ("run missions/tour.yaml", RunMission("missions/tour.yaml")),
    ("run 'my missions/a b.yaml'", RunMission("my missions/a b.yaml")),
    ("run missions/tour.yaml --no-wait", RunMission("missions/tour.yaml", wait=False)),
    ("run --no-wait missions/tour.yaml", RunMission("missions/tour.yaml", wait=False)),
    ("pause", Pause()),
    ("resume", Resume()),
    ("wait settled", WaitSettled()),
    ("wait settled timeout 20", WaitSettled(20.0)),
    ("wait mission", WaitMission()),
    ("wait mission timeout 300", WaitMission(300.0)),
    ("sleep 1.5", Sleep(1.5)),
    ("log on", Log(True)),
    ("log off", Log(False)),
    ("help", Help()),
    ("help formation", Help("formation")),
    ("quit", Quit()),
    ("quit --leave-flying", Quit(leave_flying=True)),
    ("  formation   triangle   # a comment", Formation("triangle")),
]


@pytest.mark.parametrize("line, expected", VALID, ids=[v[0] for v in VALID])
def test_every_command_parses(line, expected):
    assert parse_command(line) == expected


def test_every_command_of_the_table_is_covered():
    assert {line.split()[0].lower() for line, _ in VALID} == set(COMMANDS)


@pytest.mark.parametrize("line", ["", "   ", "# only a comment", "\n"])
def test_blank_lines_and_comments_are_nothing(line):
    assert parse_command(line) is None


@pytest.mark.parametrize("shape", SHAPES)
def test_every_shape_parses(shape):
    assert parse_command(f"formation {shape}") == Formation(shape)


ERRORS = [
    ("fromation wedge", "'fromation' is not a command (did you mean 'formation'?); type help for the list"),
    ("xyzzy", "'xyzzy' is not a command; type help for the list"),
    ("formation", "formation: missing SHAPE; usage: formation SHAPE [spacing S] [heading DEG] [assign fixed|optimal]"),
    ("formation wege", ("formation: 'wege' is not a formation (did you mean 'wedge'?); shapes: row, column, triangle, "
     "wedge, circle, grid")),
    ("formation star", "formation: 'star' is not a formation; shapes: row, column, triangle, wedge, circle, grid"),
    ("formation row spacing -2", "formation: spacing -2 is not allowed; allowed: > 0 m and <= 100 m"),
    ("formation row spacing 0", "formation: spacing 0 is not allowed; allowed: > 0 m and <= 100 m"),
    ("formation row spacing wide", ("formation: spacing 'wide' is not a number; usage: formation SHAPE [spacing S] "
     "[heading DEG] [assign fixed|optimal]")),
    ("formation row spacing nan", "formation: spacing nan is not allowed; allowed: > 0 m and <= 100 m"),
    ("formation row heading 400", "formation: heading 400 is not allowed; allowed: >= -360 deg and <= 360 deg"),
    ("formation row spacing", ("formation: option 'spacing' needs a value; usage: formation SHAPE [spacing S] "
     "[heading DEG] [assign fixed|optimal]")),
    ("formation row spacing 3 spacing 4", ("formation: option 'spacing' given twice; usage: formation SHAPE "
     "[spacing S] [heading DEG] [assign fixed|optimal]")),
    ("formation row spacng 3", ("formation: unknown option 'spacng' (did you mean 'spacing'?); usage: formation "
     "SHAPE [spacing S] [heading DEG] [assign fixed|optimal]")),
    ("formation row assign best", "formation: assign 'best' is not an assignment; allowed: fixed, optimal"),
    ("formation row assign optimla", ("formation: assign 'optimla' is not an assignment (did you mean 'optimal'?); "
     "allowed: fixed, optimal")),
    ("avoidance papr", "avoidance: 'papr' is not an avoidance mode (did you mean 'paper'?); usage: avoidance planned|paper"),
    ("avoidance", "avoidance: missing planned or paper; usage: avoidance planned|paper"),
    ("spacing", "spacing: missing S; usage: spacing S"),
    ("spacing -1", "spacing: spacing -1 is not allowed; allowed: > 0 m and <= 100 m"),
    ("spacing 3 4", "spacing: unexpected argument '4'; usage: spacing S"),
    ("heading", "heading: missing DEG; usage: heading DEG"),
    ("move 10", "move: needs the destination N E (metres north and east); usage: move N E [speed V]"),
    ("move", "move: needs the destination N E (metres north and east); usage: move N E [speed V]"),
    ("move 10 0 speed 20", "move: speed 20 is not allowed; allowed: > 0 m/s and <= 12 m/s"),
    ("move 10 0 speed -1", "move: speed -1 is not allowed; allowed: > 0 m/s and <= 12 m/s"),
    ("move 10 0 fast 2", "move: unknown option 'fast'; usage: move N E [speed V]"),
    ("move north 0", "move: N 'north' is not a number; usage: move N E [speed V]"),
    ("move 20000 0", "move: N 20000 is not allowed; allowed: >= -10000 m and <= 10000 m"),
    ("takeoff 0", "takeoff: ALT 0 is not allowed; allowed: > 0 m and <= 120 m"),
    ("takeoff 500", "takeoff: ALT 500 is not allowed; allowed: > 0 m and <= 120 m"),
    ("takeoff 5 6", "takeoff: unexpected argument '6'; usage: takeoff [ALT]"),
    ("altitude", "altitude: missing ALT; usage: altitude ALT"),
    ("altitude -3", "altitude: ALT -3 is not allowed; allowed: > 0 m and <= 120 m"),
    ("repulsion", "repulsion: missing on, off, gain G or safe D; usage: repulsion on|off|gain G|safe D"),
    ("repulsion of", ("repulsion: 'of' is not a repulsion setting (did you mean 'off'?); usage: repulsion "
     "on|off|gain G|safe D")),
    ("repulsion gain", "repulsion: missing G; usage: repulsion on|off|gain G|safe D"),
    ("repulsion gain 0", "repulsion: gain 0 is not allowed; allowed: > 0 1/s and <= 100 1/s"),
    ("repulsion safe -2", "repulsion: safe -2 is not allowed; allowed: > 0 m and <= 100 m"),
    ("repulsion on now", "repulsion: unexpected argument 'now'; usage: repulsion on|off|gain G|safe D"),
    ("hold 5", "hold: unexpected argument '5'; usage: hold"),
    ("land now", "land: unexpected argument 'now'; usage: land"),
    ("abort please", "abort: unexpected argument 'please'; usage: abort"),
    ("status all", "status: unexpected argument 'all'; usage: status"),
    ("run", "run: missing MISSION (a mission file); usage: run MISSION [--no-wait]"),
    ("run a.yaml b.yaml", "run: unexpected argument 'b.yaml'; usage: run MISSION [--no-wait]"),
    ("run --no-wait", "run: missing MISSION (a mission file); usage: run MISSION [--no-wait]"),
    ("run --nowait", "run: unknown option '--nowait' (did you mean '--no-wait'?); usage: run MISSION [--no-wait]"),
    ("run a.yaml --no-wait --no-wait", "run: --no-wait is given once; usage: run MISSION [--no-wait]"),
    ("pause 3", "pause: unexpected argument '3'; usage: pause"),
    ("resume x", "resume: unexpected argument 'x'; usage: resume"),
    ("wait", "wait: missing what to wait for (settled or mission); usage: wait settled|mission [timeout S]"),
    ("wait setled", ("wait: 'setled' is not something to wait for (did you mean 'settled'?); usage: wait "
     "settled|mission [timeout S]")),
    ("wait settled timeout -1", "wait: timeout -1 is not allowed; allowed: > 0 s and <= 3600 s"),
    ("wait settled after 3", "wait: unknown option 'after'; usage: wait settled|mission [timeout S]"),
    ("sleep", "sleep: missing S (seconds); usage: sleep S"),
    ("sleep -1", "sleep: S -1 is not allowed; allowed: > 0 s and <= 3600 s"),
    ("log", "log: missing on or off; usage: log on|off"),
    ("log maybe", "log: 'maybe' is neither on nor off; usage: log on|off"),
    ("help fly", "help: 'fly' is not a command; type help for the list"),
    ("help formaton", "help: 'formaton' is not a command (did you mean 'formation'?); type help for the list"),
    ("quit now", "quit: unknown option 'now'; usage: quit [--leave-flying]"),
    ("quit --leave", "quit: unknown option '--leave' (did you mean '--leave-flying'?); usage: quit [--leave-flying]"),
    ("run 'unclosed", "cannot read the line (No closing quotation); quote paths with spaces"),
]


@pytest.mark.parametrize("line, message", ERRORS, ids=[e[0] for e in ERRORS])
def test_every_error_is_one_clear_line(line, message):
    with pytest.raises(CommandError) as info:
        parse_command(line)
    assert str(info.value) == message
    assert "\n" not in str(info.value)


def test_help_lists_every_command_with_its_usage():
    text = help_text()
    for spec in COMMANDS.values():
        assert spec.usage in text
    assert help_text("move").startswith("move N E [speed V]\n")


@pytest.mark.parametrize(
    "text, expected",
    [
        ("", list(COMMANDS)),
        ("fo", ["formation"]),
        ("formation ", list(SHAPES)),
        ("formation w", ["wedge"]),
        ("formation wedge ", ["spacing", "heading", "assign"]),
        ("formation wedge spacing 3 ", ["heading", "assign"]),
        ("formation wedge assign ", ["fixed", "optimal"]),
        ("formation wedge spacing ", []),
        ("repulsion ", ["on", "off", "gain", "safe"]),
        ("log o", ["on", "off"]),
        ("help st", ["status"]),
        ("quit ", ["--leave-flying"]),
        ("run a.yaml ", ["--no-wait"]),
        ("run ", []),
        ("wait ", ["settled", "mission"]),
        ("wait settled ", ["timeout"]),
        ("move 1 2 ", ["speed"]),
        ("land ", []),
    ],
)
def test_completion_of_commands_shapes_and_options(text, expected):
    assert completions(text) == expected
