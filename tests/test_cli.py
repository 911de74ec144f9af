"""Bad input on the command line: one line on stderr naming what is wrong, exit code 2, nothing flies."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MISSION = str(ROOT / "missions" / "fig09-row-keeping.yaml")


def swarmctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarmctl", *args], cwd=ROOT, capture_output=True, text=True, timeout=60, check=False
    )


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["fly", MISSION, "--connect", "udpin://0.0.0.0:14600", "--connect", "udpin://0.0.0.0:14600",
          "--connect", "udpin://0.0.0.0:14601", "--connect", "udpin://0.0.0.0:14602"], "14600"),
        (["fly", MISSION, "--px4", "11"], "--px4 11"),
        (["fly", MISSION, "--px4", "4", "--connect", "udpin://0.0.0.0:14540"], "exclude each other"),
        (["fly", MISSION, "--px4", "4", "--speed", "max"], "--speed"),
        (["fly", MISSION, "--px4", "2"], "needs 4 vehicles"),
        (["fly", MISSION, "--backend", "mavsdk"], "--connect"),
        (["fly", "missions/nope.yaml"], "cannot read"),
        (["fly", MISSION, "--plot"], "--log"),
        (["sim", "--vehicles", "0"], "--vehicles"),
        (["fly", MISSION, "--speed", "max", "--summary", "missions"], "--summary missions: is a directory"),
        (["fly", MISSION, "--speed", "max", "--summary", "/proc/x.json"], "--summary /proc/x.json"),
        (["fly", MISSION, "--speed", "max", "--log", "README.md"], "--log README.md: is not a directory"),
        (["fly", MISSION, "--speed", "max", "--log", "/proc/nope"], "--log /proc/nope: cannot write"),
        (["fly", MISSION, "--speed", "max", "--seed", "-5"], "--seed -5"),
        (["fly", MISSION, "--speed", "max", "--seed", str(2**40)], "--seed"),
        (["fly", MISSION, "--speed", "max", "--interactive", "--summary", "missions"], "--summary missions"),
        (["shell", "--speed", "max", "--summary", "/proc/x.json"], "--summary /proc/x.json"),
        (["shell", "--speed", "max", "--log", "/proc/nope"], "--log /proc/nope"),
        (["shell", "--vehicles", "0"], "--vehicles 0"),
        (["fly", MISSION, "--speed", "max", "--log", ""], "--log: the directory name is empty"),
        (["validate", MISSION, "--vehicles", "0"], "--vehicles 0"),
        (["fly", MISSION, "--connect", "udpin://0.0.0.0:99999"], "99999"),
        (["fly", MISSION, "--connect", "udpin://0.0.0.0:14600", "--connect", "udpin://127.0.0.1:14600",
          "--connect", "udpin://0.0.0.0:14601", "--connect", "udpin://0.0.0.0:14602"], "UDP port 14600 is also given"),
        (["fly", MISSION, "--seed", "abc"], "--seed: invalid int value"),
        (["fly", MISSION, "--px4", "4", "--view-public"], "--view-public"),
        (["fly", MISSION, "--connect", "udpin://0.0.0.0:14540 "], "has a space in it"),
        (["sim", "--wind", "-1,0,0"], "give that as --wind=VALUE"),
        (["fly", MISSION, "--on-interrupt", "crash"], "--on-interrupt"),
        (["fly", MISSION, "--bogus"], "unrecognized arguments: --bogus"),
        (["fly"], "required: mission"),
        (["sim", "--vehicles", "4", "--seed", "-1"], "--seed: -1 is out of range; allowed: an integer 0..4294967295"),
        (["experiments", "--seed", "-1"], "--seed: -1 is out of range"),
    ],
)
def test_bad_command_lines_give_one_line_and_exit_2(args, fragment):
    result = swarmctl(*args)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and fragment in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def test_validate_reports_ok_and_errors(tmp_path):
    ok = swarmctl("validate", MISSION)
    assert ok.returncode == 0 and "ok (fig09-row-keeping, 4 vehicles" in ok.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: b\nvehicles: 4\nsteps:\n  - takeoff\n  - formation: {shape: row, spacing_m: -2}\n  - land\n")
    result = swarmctl("validate", str(bad))
    assert result.returncode == 2
    assert result.stderr.strip().startswith(f"{bad}:5:") and "spacing_m" in result.stderr


def test_subcommands_own_their_help():
    for name in ("sim", "experiments"):
        result = swarmctl(name, "--help")
        assert result.returncode == 0, result.stderr
        assert result.stdout.startswith("usage:") and "--help" not in result.stderr


@pytest.mark.parametrize(
    "module, args, fragment",
    [
        ("swarmctl.study.soak", ["--faults", "-1"], "--faults: -1 is out of range; allowed: an integer >= 0"),
        ("swarmctl.study.soak", ["--vehicles", "0"], "--vehicles: 0 is out of range; allowed: an integer 2..100"),
        ("swarmctl.study.soak", ["--minutes", "nan"], "--minutes"),
        ("swarmctl.study.random_missions", ["--seed", "-1"], "--seed: -1 is out of range"),
        ("swarmctl.study.random_missions", ["--count", "0"], "--count: 0 is out of range"),
    ],
)
def test_the_studies_bad_options_give_one_line_and_exit_2(module, args, fragment):
    result = subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True,
                            timeout=60, check=False)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and fragment in lines[0], result.stderr


@pytest.mark.parametrize(
    "module, args, fragment",
    [
        ("swarmctl.study.view_bench", ["--vehicles", "0"], "--vehicles: 0 is out of range"),
        ("swarmctl.study.safety_bench", ["--repeats", "0"], "--repeats: 0 is out of range"),
        ("swarmctl.study.experiments", ["--rate", "nan"], "--rate: 'nan': allowed: a finite number > 0"),
        ("swarmctl.study.compare", ["--jobs", "0"], "--jobs: 0 is out of range"),
        ("swarmctl.study.soak", ["--minutes", "0"], "--minutes: '0'"),
        ("swarmctl.study.random_missions", ["--count", "0"], "--count: 0 is out of range"),
        # found wrong after parsing: said by the entry point as one line, not as a traceback
        ("swarmctl.report.plot", ["/nonexistent"], "/nonexistent: no ticks.csv"),
    ],
)
def test_the_studies_refuse_bad_options_in_one_line(module, args, fragment):
    result = subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True,
                            timeout=60, check=False)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and lines[0].startswith(f"python -m {module}: ") and fragment in lines[0], result.stderr


def test_output_cut_short_by_its_reader_is_no_traceback():
    tour = str(ROOT / "missions" / "tour.yaml")
    process = subprocess.Popen([sys.executable, "-m", "swarmctl", "validate", MISSION, tour], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert process.stdout is not None and process.stderr is not None
    process.stdout.close()  # as `| head -0` does: gone before the first line (the import alone takes longer)
    err = process.stderr.read()
    assert process.wait(timeout=60) == 141, err
    assert err == ""
