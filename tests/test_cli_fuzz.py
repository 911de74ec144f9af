"""Fuzzing the command line's options (paths, numbers, combinations), in the spirit of the malformed mission
corpus: whatever is typed, swarmctl answers with a documented exit code and never a traceback; bad input (2)
is found before anything flies, so no summary is written."""

from __future__ import annotations

import contextlib
import io
import os
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmctl.cli import main

TINY = "name: tiny\nvehicles: 2\nsteps:\n  - takeoff\n  - formation: {shape: row}\n  - land\n"


@pytest.fixture(scope="module")
def place(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("fuzz")
    (root / "tiny.yaml").write_text(TINY)
    (root / "bad.yaml").write_text("name: bad\nvehicles: 2\nsteps: [takeoff, {formation: {shape: rwo}}, land]\n")
    (root / "deep.yaml").write_text("name: x\nvehicles: 2\nsteps: " + "[" * 2000 + "\n")
    (root / "binary.yaml").write_bytes(b"\xff\xfe\x00garbage")
    (root / "a_dir").mkdir()
    (root / "a_file").write_text("not a directory\n")
    (root / "empty.txt").write_text("")
    os.mkfifo(root / "fifo")
    return root


def missions(root: Path) -> st.SearchStrategy[str]:
    return st.sampled_from(
        [str(root / n) for n in ("tiny.yaml", "bad.yaml", "deep.yaml", "binary.yaml", "a_dir", "fifo", "nope.yaml")]
        + ["/dev/zero", "/dev/null", "", "-", "missions/tour.yaml"]
    )


def output_paths(root: Path) -> st.SearchStrategy[str]:
    # Fresh names are numbered by the draw so that a written file is seen as this run's.
    return st.one_of(
        st.sampled_from([str(root / "a_dir"), str(root / "a_file"), "/proc/nope", "/proc/x.json", "", " ",
                         "relative-out", str(root / "a_file" / "below"), "/dev/null"]),
        st.integers(0, 10**9).map(lambda k: str(root / "out" / f"new-{k}")),
    )


NUMBERS = st.one_of(
    st.integers(-(2**70), 2**70).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e400", "0x10", "", " ", "1.5", "-0", "abc", "٣"]),
)
# A speed that flies is always "max": anything slower would fly in real time.
SPEEDS = st.sampled_from(["max", "MAX", "0", "0.5", "-1", "nan", "inf", "1e400", "abc", ""])
# No URL that could open a connection: the fuzz must not wait for vehicles.
URLS = st.sampled_from(["foo", "udpin://0.0.0.0:99999", "udpin://0.0.0.0:0", "serial://", "tcpin://:x", "", "http://x"])


@st.composite
def command_lines(draw: st.DrawFn, root: Path) -> list[str]:
    command = draw(st.sampled_from(["fly", "validate", "shell"]))
    argv = [command]
    if command != "shell":
        argv.append(draw(missions(root)))
    options: list[list[str]] = []
    if command in ("fly", "shell"):
        candidates = {
            "--speed": SPEEDS,
            "--log": output_paths(root),
            "--summary": output_paths(root),
            "--backend": st.sampled_from(["mock", "mavsdk", "px5"]),
            "--connect": URLS,
            "--px4": st.one_of(st.integers(-5, 0).map(str), st.integers(11, 10**6).map(str), NUMBERS),
        }
        if command == "fly":
            candidates["--seed"] = NUMBERS
            candidates["--on-interrupt"] = st.sampled_from(["land", "hold", "rtl"])
        else:
            candidates["--vehicles"] = st.one_of(st.integers(-3, 1100).map(str), NUMBERS)
        for name in draw(st.lists(st.sampled_from(sorted(candidates)), max_size=5)):
            options.append([name, draw(candidates[name])])
        if command == "fly":
            for flag in draw(st.lists(st.sampled_from(["--quiet", "--interactive", "--verbose-typo"]), max_size=2)):
                options.append([flag])
    else:
        if draw(st.booleans()):
            options.append(["--vehicles", draw(st.one_of(st.integers(-3, 1100).map(str), NUMBERS))])
    for option in options:
        argv += option
    if command in ("fly", "shell") and "--speed" not in argv:
        argv += ["--speed", "max"]
    return argv


def run(argv: list[str], stdin_path: Path) -> tuple[int, str]:
    err, out = io.StringIO(), io.StringIO()
    with open(stdin_path) as stdin, contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        saved, sys.stdin = sys.stdin, stdin
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: usage line and error, exit 2
            code = exc.code if isinstance(exc.code, int) else 2
        finally:
            sys.stdin = saved
    return code, err.getvalue() + out.getvalue()


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(data=st.data())
def test_any_command_line_ends_with_a_documented_exit_code_and_no_traceback(place: Path, data: st.DataObject) -> None:
    argv = data.draw(command_lines(place))
    summaries = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--summary"]
    before = {s: (place / s).exists() for s in summaries}
    with contextlib.chdir(place):  # relative paths land in the fuzz directory, never in the checkout
        code, text = run(argv, place / "empty.txt")
    assert code in (0, 1, 2), (argv, code, text)
    assert "Traceback" not in text, (argv, text)
    if code == 2:
        lines = [line for line in text.splitlines() if line.strip()]
        assert lines, argv
        usage = any(line.startswith("usage:") for line in lines)
        assert usage or len(lines) == 1, (argv, text)  # one line, or argparse's usage and its error
        for summary in summaries:  # bad input: nothing flew, nothing was written
            if not before[summary] and summary.strip() and summary != "/dev/null":
                assert not (place / summary).is_file(), (argv, text)
