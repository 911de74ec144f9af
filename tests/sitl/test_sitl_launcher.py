"""sitl/px4_sitl.py: command construction, spawn grid, and start/status/stop with a fake px4 binary."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import stat
import sys
import time
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _load_launcher() -> ModuleType:
    spec = importlib.util.spec_from_file_location("px4_sitl", ROOT / "sitl" / "px4_sitl.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["px4_sitl"] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


px4_sitl = _load_launcher()

FAKE_PX4 = f"""#!{sys.executable}
# Stands in for PX4: records how it was started, binds its end of the API link as PX4 does (base+40+K, the base
# 14540 as PX4's or FAKE_PX4_API_BASE's), then waits to be stopped. FAKE_PX4_FAIL: it says an error and ends instead; FAKE_PX4_SILENT: it never binds.
import json, os, signal, socket, sys, time
if os.environ.get("FAKE_PX4_IGNORE_TERM"):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
with open("fake_px4.json", "w") as f:
    json.dump({{"argv": sys.argv, "cwd": os.getcwd(),
               "env": {{k: v for k, v in os.environ.items() if k.startswith("PX4_")}}}}, f)
if os.environ.get("FAKE_PX4_FAIL"):
    print("INFO  [px4] startup script: /bin/sh etc/init.d-posix/rcS 0")
    print("ERROR [px4] PX4 server already running for instance 0")
    sys.exit(1)
link = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
if not os.environ.get("FAKE_PX4_SILENT"):
    base = int(os.environ.get("FAKE_PX4_API_BASE", "14540"))
    link.bind(("0.0.0.0", base + 40 + int(sys.argv[sys.argv.index("-i") + 1])))
print("INFO  [px4] startup done", flush=True)
if os.environ.get("FAKE_PX4_ORPHAN"):  # starts a child (as instance 0 starts Gazebo's server), then ends
    import subprocess
    child = subprocess.Popen(["sleep", "60"])
    with open("child.pid", "w") as f:
        f.write(str(child.pid))
    time.sleep(0.5)
    os._exit(0)
if os.environ.get("FAKE_PX4_STUBBORN_CHILD"):  # a child that ignores SIGTERM (a Gazebo server slow to obey)
    import subprocess
    subprocess.Popen([sys.executable, "-c", "import os, signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                      "open('child.pid', 'w').write(str(os.getpid())); time.sleep(60)"])
while True:
    time.sleep(0.05)
"""


def _free_api_base() -> int:
    """An API base port whose 10 API ports and PX4's own ends of them (+40) are all free: the fake PX4s do not
    take the real PX4 SITL's ports, so these tests pass while PX4 SITL or `swarmctl sim` runs beside them."""
    bound = px4_sitl._udp_sockets() or {}
    for base in range(24540, 60000, 100):
        ports = [base + k for k in range(px4_sitl.MAX_INSTANCES)]
        if not any(p in bound or p + px4_sitl.LOCAL_PORT_OFFSET in bound for p in ports):
            return base
    raise AssertionError("no free range of UDP ports for the fake PX4s")


API_BASE = _free_api_base()


@pytest.fixture()
def px4_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setattr(px4_sitl, "API_BASE_PORT", API_BASE)
    monkeypatch.setenv("FAKE_PX4_API_BASE", str(API_BASE))
    build = tmp_path / "PX4-Autopilot" / "build" / "px4_sitl_default"
    (build / "bin").mkdir(parents=True)
    (build / "etc").mkdir()
    binary = build / "bin" / "px4"
    binary.write_text(FAKE_PX4)
    binary.chmod(binary.stat().st_mode | stat.S_IXUSR)
    return tmp_path / "PX4-Autopilot"


def _wait_for(path: Path, timeout_s: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():
            try:
                return json.loads(path.read_text())
            except ValueError:
                pass  # written but not complete yet
        time.sleep(0.02)
    raise AssertionError(f"{path} never appeared")


def test_plan_matches_px4_multi_instance_invocation(tmp_path: Path) -> None:
    px4 = Path("/opt/PX4")
    plans = px4_sitl.plan_instances(3, px4, tmp_path, home=(47.0, 8.0, 400.0), spacing_m=10.0)
    assert [p.sysid for p in plans] == [1, 2, 3]
    assert [p.api_port for p in plans] == [14540, 14541, 14542]
    for k, plan in enumerate(plans):
        assert plan.argv == [
            "/opt/PX4/build/px4_sitl_default/bin/px4",
            "-i",
            str(k),
            "-d",
            "/opt/PX4/build/px4_sitl_default/etc",
        ]
        assert plan.cwd == str(tmp_path / f"instance_{k}")
        assert plan.env["PX4_SYS_AUTOSTART"] == "10040"
        assert plan.env["PX4_SIMULATOR"] == "sihsim"
        assert plan.env["PX4_SIM_MODEL"] == "sihsim_quadx"
        assert plan.env["PX4_PARAM_COM_OBL_RC_ACT"] == "5"
        assert plan.env["PX4_PARAM_COM_RC_IN_MODE"] == "4"
        assert plan.env["PX4_PARAM_NAV_RCL_ACT"] == "0"
        assert plan.env["PX4_PARAM_NAV_DLL_ACT"] == "0"
        assert "PX4_GZ_STANDALONE" not in plan.env
    # 3 vehicles -> 2x2 grid, north varying fastest: (0,0), (10,0), (0,10).
    assert [p.offset_ne_m for p in plans] == [(0.0, 0.0), (10.0, 0.0), (0.0, 10.0)]
    assert plans[0].env["PX4_HOME_LAT"] == "47.0000000"
    assert plans[0].env["PX4_HOME_ALT"] == "400.00"
    # 10 m north = 10 / 111195 deg of latitude; 10 m east = that / cos(47 deg) of longitude.
    deg_per_m = 360.0 / (2 * math.pi * px4_sitl.EARTH_RADIUS_M)
    assert float(plans[1].env["PX4_HOME_LAT"]) == pytest.approx(47.0 + 10 * deg_per_m, abs=2e-7)
    assert float(plans[1].env["PX4_HOME_LON"]) == pytest.approx(8.0, abs=1e-7)
    assert float(plans[2].env["PX4_HOME_LON"]) == pytest.approx(
        8.0 + 10 * deg_per_m / math.cos(math.radians(47.0)), abs=2e-7
    )


def test_user_params_override_defaults_and_are_validated(tmp_path: Path) -> None:
    params = px4_sitl.parse_params(["com_obl_rc_act=1", "MPC_XY_VEL_MAX=5.0"])
    plans = px4_sitl.plan_instances(1, Path("/p"), tmp_path, params=params)
    assert plans[0].env["PX4_PARAM_COM_OBL_RC_ACT"] == "1"
    assert plans[0].env["PX4_PARAM_MPC_XY_VEL_MAX"] == "5.0"
    for bad in ("NOVALUE", "=3", "BAD NAME=1", "ÄÖ=1"):
        with pytest.raises(px4_sitl.LauncherError, match="NAME=VALUE"):
            px4_sitl.parse_params([bad])
    for bad, said in (("COM_X=a b", "a finite number"), ("COM_X=nan", "a finite number"),
                      ("A_NAME_LONGER_THAN_16=1", "at most 16"), ("MAV_SYS_ID=7", "sysid K\\+1")):
        with pytest.raises(px4_sitl.LauncherError, match=said):
            px4_sitl.parse_params([bad])


def test_gazebo_plan(tmp_path: Path) -> None:
    plans = px4_sitl.plan_instances(2, Path("/p"), tmp_path, spacing_m=5.0, gazebo=True)
    assert plans[0].env["PX4_SIM_MODEL"] == "gz_x500"
    assert plans[0].env["PX4_SYS_AUTOSTART"] == "4001"
    assert "PX4_GZ_STANDALONE" not in plans[0].env
    assert plans[1].env["PX4_GZ_STANDALONE"] == "1"
    assert plans[1].env["PX4_GZ_MODEL_POSE"] == "0,5"  # ENU: x east 0, y north 5
    assert "PX4_SIMULATOR" not in plans[1].env


@pytest.mark.parametrize("count", [0, 11])
def test_instance_count_limited_by_px4_ports(tmp_path: Path, count: int) -> None:
    with pytest.raises(px4_sitl.LauncherError, match="14540"):
        px4_sitl.plan_instances(count, Path("/p"), tmp_path)


def test_bad_home_and_spacing(tmp_path: Path) -> None:
    with pytest.raises(px4_sitl.LauncherError, match="LAT,LON,ALT"):
        px4_sitl.parse_home("47,8")
    with pytest.raises(px4_sitl.LauncherError, match="latitude"):
        px4_sitl.parse_home("95,8,0")
    with pytest.raises(px4_sitl.LauncherError, match="spacing"):
        px4_sitl.plan_instances(2, Path("/p"), tmp_path, spacing_m=0.0)


def test_start_status_stop_with_fake_px4(px4_dir: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    plans = px4_sitl.plan_instances(2, px4_dir, run_dir, params={"MIS_TAKEOFF_ALT": "5"})
    state = px4_sitl.start(plans, run_dir, px4_dir)
    try:
        assert len(state.instances) == 2
        for k, plan in enumerate(plans):
            record = _wait_for(Path(plan.cwd) / "fake_px4.json")
            assert record["argv"][1:] == [
                "-i",
                str(k),
                "-d",
                str(px4_dir / "build" / "px4_sitl_default" / "etc"),
            ]
            assert Path(record["cwd"]) == run_dir / f"instance_{k}"
            assert record["env"]["PX4_PARAM_MIS_TAKEOFF_ALT"] == "5"
            assert record["env"]["PX4_HOME_LAT"] == plan.env["PX4_HOME_LAT"]
        saved = json.loads((run_dir / px4_sitl.STATE_FILE).read_text())
        assert [i["pid"] for i in saved["instances"]] == [i.pid for i in state.instances]
        assert [alive for _, alive in px4_sitl.status(run_dir)] == [True, True]
        # A second start while they run is refused.
        with pytest.raises(px4_sitl.LauncherError, match="still running"):
            px4_sitl.start(plans, run_dir, px4_dir)
    finally:
        results = px4_sitl.stop(run_dir, timeout_s=5.0)
    assert results == [(0, "terminated"), (1, "terminated")]
    assert not (run_dir / px4_sitl.STATE_FILE).exists()
    assert px4_sitl.status(run_dir) == []
    for instance in state.instances:
        with pytest.raises(ProcessLookupError):
            os.kill(instance.pid, 0)


def test_stop_escalates_to_sigkill(px4_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FAKE_PX4_IGNORE_TERM", "1")
    run_dir = tmp_path / "run"
    plans = px4_sitl.plan_instances(1, px4_dir, run_dir)
    px4_sitl.start(plans, run_dir, px4_dir)
    _wait_for(Path(plans[0].cwd) / "fake_px4.json")  # the SIGTERM handler is installed before this is written
    assert px4_sitl.stop(run_dir, timeout_s=0.5) == [(0, "killed")]


def test_restart_gets_fresh_working_directories(px4_dir: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    plans = px4_sitl.plan_instances(1, px4_dir, run_dir)
    px4_sitl.start(plans, run_dir, px4_dir)
    _wait_for(Path(plans[0].cwd) / "fake_px4.json")
    px4_sitl.stop(run_dir, timeout_s=5.0)
    stale = Path(plans[0].cwd) / "parameters.bson"
    stale.write_text("saved by an earlier run")
    px4_sitl.start(plans, run_dir, px4_dir)
    try:
        assert not stale.exists()
    finally:
        px4_sitl.stop(run_dir, timeout_s=5.0)


def test_foreign_directory_is_not_deleted(px4_dir: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    (run_dir / "instance_0").mkdir(parents=True)
    (run_dir / "instance_0" / "precious.txt").write_text("keep me")
    plans = px4_sitl.plan_instances(1, px4_dir, run_dir)
    with pytest.raises(px4_sitl.LauncherError, match="not made by this launcher"):
        px4_sitl.start(plans, run_dir, px4_dir)
    assert (run_dir / "instance_0" / "precious.txt").read_text() == "keep me"


def test_missing_build_is_a_clear_error(tmp_path: Path) -> None:
    plans = px4_sitl.plan_instances(1, tmp_path, tmp_path / "run")
    with pytest.raises(px4_sitl.LauncherError, match="make px4_sitl"):
        px4_sitl.start(plans, tmp_path / "run", tmp_path)


def test_stale_state_with_dead_pids_is_not_running(px4_dir: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    dead = px4_sitl.InstanceState(
        index=0,
        pid=2**22 + 12345,
        start_ticks=1,
        sysid=1,
        api_port=14540,
        home=[0.0, 0.0, 0.0],
        cwd="x",
        log="y",
    )
    px4_sitl.save_state(run_dir, px4_sitl.RunState(px4_dir=str(px4_dir), gazebo=False, instances=[dead]))
    assert px4_sitl.status(run_dir) == [(dead, False)]
    assert px4_sitl.stop(run_dir, timeout_s=0.1) == [(0, "not running")]


def test_cli_start_status_stop(px4_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = tmp_path / "run"
    assert (
        px4_sitl.main(
            [
                "start",
                "--vehicles",
                "2",
                "--px4-dir",
                str(px4_dir),
                "--run-dir",
                str(run_dir),
                "--home",
                "47.0,8.0,400",
                "--param",
                "COM_OF_LOSS_T=1.0",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert f"sysid 1  udpin://0.0.0.0:{API_BASE}" in out and f"sysid 2  udpin://0.0.0.0:{API_BASE + 1}" in out
    _wait_for(run_dir / "instance_1" / "fake_px4.json")
    assert px4_sitl.main(["status", "--run-dir", str(run_dir)]) == 0
    assert capsys.readouterr().out.count("running") == 2
    assert px4_sitl.main(["stop", "--run-dir", str(run_dir), "--timeout", "5"]) == 0
    assert capsys.readouterr().out.splitlines() == ["instance 0: terminated", "instance 1: terminated"]
    assert (
        px4_sitl.main(["start", "--vehicles", "12", "--px4-dir", str(px4_dir), "--run-dir", str(run_dir)])
        == 2
    )
    assert "1..10" in capsys.readouterr().err


@pytest.mark.parametrize("layout", ["grid", "row", "column"])
def test_mission_layout_spawns_where_the_mock_does(layout: str) -> None:
    from swarmctl.vehicles.mock import spawn_positions

    offsets = px4_sitl.mission_offsets(5, layout, 3.0)
    expected = spawn_positions(5, layout, 3.0)[:, :2]
    assert [coordinate for pair in offsets for coordinate in pair] == pytest.approx(expected.ravel(), abs=1e-12)


def test_mission_layout_places_instances_around_home(tmp_path: Path) -> None:
    fake = tmp_path / "PX4-Autopilot"
    (fake / "build" / "px4_sitl_default" / "bin").mkdir(parents=True)
    (fake / "build" / "px4_sitl_default" / "etc").mkdir()
    (fake / "build" / "px4_sitl_default" / "bin" / "px4").write_text("")
    plans = px4_sitl.plan_instances(4, fake, tmp_path / "run", spacing_m=3.0, layout="row")
    assert [p.offset_ne_m for p in plans] == [(0.0, -4.5), (0.0, -1.5), (0.0, 1.5), (0.0, 4.5)]
    with pytest.raises(px4_sitl.LauncherError, match="--layout"):
        px4_sitl.mission_offsets(4, "ring", 3.0)


def _start_cli(px4_dir: Path, run_dir: Path, *extra: str) -> int:
    return px4_sitl.main(["start", "-n", "2", "--px4-dir", str(px4_dir), "--run-dir", str(run_dir), *extra])


def test_start_fails_when_px4_ends_while_starting_and_quotes_its_error(
    px4_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("FAKE_PX4_FAIL", "1")
    assert _start_cli(px4_dir, tmp_path / "run") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ended while starting: ERROR [px4] PX4 server already running" in err[0], err
    assert px4_sitl.status(tmp_path / "run") == []  # nothing left recorded, nothing left running


def test_start_fails_when_px4_never_binds_its_api_link(
    px4_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("FAKE_PX4_SILENT", "1")
    assert _start_cli(px4_dir, tmp_path / "run", "--ready-timeout", "1") == 2
    assert "instance(s) 0, 1 not up within 1 s" in capsys.readouterr().err
    assert px4_sitl.status(tmp_path / "run") == []


def test_a_port_bound_by_another_program_is_not_taken_for_px4_up(
    px4_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import socket

    # Another program binds PX4's ports once the launcher has found them free (two started at the same moment).
    monkeypatch.setattr(px4_sitl, "_udp_port_taken", lambda port: False)
    monkeypatch.setenv("FAKE_PX4_SILENT", "1")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b:
        a.bind(("0.0.0.0", API_BASE + 40))
        b.bind(("0.0.0.0", API_BASE + 41))
        assert _start_cli(px4_dir, tmp_path / "run", "--ready-timeout", "1") == 2
    assert "instance(s) 0, 1 not up within 1 s" in capsys.readouterr().err
    assert px4_sitl.status(tmp_path / "run") == []


def test_a_port_is_bound_by_the_process_that_holds_its_socket(tmp_path: Path) -> None:
    import socket
    import subprocess

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as link:
        link.bind(("127.0.0.1", 0))
        port = link.getsockname()[1]
        sockets = px4_sitl._udp_sockets()
        assert sockets is not None and port in sockets

        def instance(pid: int) -> object:
            return px4_sitl.InstanceState(0, pid, None, 1, port - px4_sitl.LOCAL_PORT_OFFSET, [0.0, 0.0, 0.0],
                                          str(tmp_path), "px4.log")

        assert px4_sitl._bound_by(instance(os.getpid()), sockets)
        other = subprocess.Popen(["sleep", "30"])
        try:
            assert not px4_sitl._bound_by(instance(other.pid), sockets)  # alive, but not its socket
        finally:
            other.kill()
            other.wait()
    assert not px4_sitl._bound_by(instance(os.getpid()), px4_sitl._udp_sockets() or {})  # closed: unbound


def test_start_refuses_while_another_holds_the_port_px4_needs(
    px4_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:  # e.g. `swarmctl sim` on PX4's ports
        other.bind(("0.0.0.0", API_BASE + 41))
        assert _start_cli(px4_dir, tmp_path / "run") == 2
    assert f"UDP port {API_BASE + 41} is taken" in capsys.readouterr().err
    assert not (tmp_path / "run" / "instance_0").exists()  # refused before anything started


def test_status_exits_1_when_a_recorded_instance_is_gone(
    px4_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = tmp_path / "run"
    assert _start_cli(px4_dir, run_dir) == 0
    state = px4_sitl.load_state(run_dir)
    os.kill(state.instances[1].pid, 9)
    deadline = time.monotonic() + 5.0
    while px4_sitl._alive(state.instances[1]) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert px4_sitl.main(["status", "--run-dir", str(run_dir)]) == 1
    assert "instance 1: pid" in capsys.readouterr().out
    px4_sitl.stop(run_dir, timeout_s=5.0)


_PID_0 = ('{"px4_dir": "/p", "instances": [{"index": 0, "pid": 0, "start_ticks": null, "sysid": 1, '
          '"api_port": 14540, "home": [0, 0, 0], "cwd": "/x", "log": "/x/px4.log"}]}')  # 0 would be our own group


@pytest.mark.parametrize("text", ["{}", "[]", '{"px4_dir": "/p", "instances": [{"index": 0}]}', _PID_0,
                                  _PID_0.replace('"pid": 0', '"pid": "123"')])
def test_a_state_file_not_written_here_is_one_line_with_what_to_do(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str
) -> None:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / px4_sitl.STATE_FILE).write_text(text)
    assert px4_sitl.main(["status", "--run-dir", str(run_dir)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "then delete the file" in err[0], err


@pytest.mark.parametrize("value", ["nan", "-5"])
def test_stop_timeout_must_be_a_number_of_seconds(tmp_path: Path, capsys: pytest.CaptureFixture[str], value) -> None:
    assert px4_sitl.main(["stop", "--run-dir", str(tmp_path), "--timeout", value]) == 2
    assert "--timeout" in capsys.readouterr().err


def test_a_restart_keeps_the_last_runs_logs(px4_dir: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    for _ in range(2):
        assert _start_cli(px4_dir, run_dir) == 0
        assert px4_sitl.main(["stop", "--run-dir", str(run_dir)]) == 0
    kept = run_dir / px4_sitl.PREVIOUS_LOGS / "instance_1" / "px4.log"
    assert "startup done" in kept.read_text()  # the first run's, moved aside before the second started
    assert (run_dir / "instance_1" / "px4.log").exists()


def test_stop_kills_what_an_ended_px4_left_running(
    px4_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = tmp_path / "run"
    child_pid_file = _start_one(px4_dir, run_dir, monkeypatch, "FAKE_PX4_ORPHAN")
    state = px4_sitl.load_state(run_dir)
    deadline = time.monotonic() + 10.0
    while (px4_sitl._alive(state.instances[0]) or not child_pid_file.exists()) and time.monotonic() < deadline:
        time.sleep(0.05)
    child = int(child_pid_file.read_text())
    os.kill(child, 0)  # still there after its parent ended
    capsys.readouterr()
    assert px4_sitl.main(["stop", "--run-dir", str(run_dir)]) == 0
    assert capsys.readouterr().out.strip() == "instance 0: not running (what it left running killed)"
    _assert_ends(child, "the child PX4 left running was not stopped")


def test_stop_kills_what_a_terminated_px4_left_running(
    px4_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = tmp_path / "run"
    child_pid_file = _start_one(px4_dir, run_dir, monkeypatch, "FAKE_PX4_STUBBORN_CHILD")
    deadline = time.monotonic() + 10.0
    while not (child_pid_file.exists() and child_pid_file.read_text()) and time.monotonic() < deadline:
        time.sleep(0.05)
    child = int(child_pid_file.read_text())  # written once it ignores SIGTERM
    capsys.readouterr()
    assert px4_sitl.main(["stop", "--run-dir", str(run_dir), "--timeout", "1"]) == 0
    # PX4 itself obeyed SIGTERM at once; the child that ignored it is what had to be killed.
    assert capsys.readouterr().out.strip() == "instance 0: killed"
    _assert_ends(child, "the child left running after its PX4 terminated was not stopped")


def test_what_a_px4_left_running_is_found_while_it_is_a_zombie_nobody_reaps(tmp_path: Path) -> None:
    """PX4 started by a process that lives on and does not reap it (another terminal's launcher, an init that
    does not reap): ended, it stays a zombie, and what it left in its group and folder is still ours."""
    import subprocess

    script = f"""
import os, signal, subprocess, sys, time
px4 = os.fork()
if px4 == 0:  # "PX4": its own session, a child that ignores SIGTERM in its folder, then it ends
    os.setsid()
    os.chdir({str(tmp_path)!r})
    subprocess.Popen([sys.executable, "-c", "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                      "open('child.pid', 'w').write(str(__import__('os').getpid())); time.sleep(60)"])
    while not os.path.exists("child.pid") or not open("child.pid").read():
        time.sleep(0.01)
    os._exit(0)
print(px4, flush=True)
time.sleep(60)  # never reaps it
"""
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None
        px4 = int(parent.stdout.readline())
        deadline = time.monotonic() + 10.0
        while not px4_sitl._zombie(px4) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert px4_sitl._zombie(px4)
        child = int((tmp_path / "child.pid").read_text())
        instance = px4_sitl.InstanceState(0, px4, px4_sitl._start_ticks(px4), 1, 14540, [0.0, 0.0, 0.0],
                                          str(tmp_path), str(tmp_path / "px4.log"))
        assert not px4_sitl._alive(instance)
        assert px4_sitl._left_running(instance) == [child]
        stranger = px4_sitl.InstanceState(0, px4, 1, 1, 14540, [0.0, 0.0, 0.0], str(tmp_path), "px4.log")
        assert px4_sitl._left_running(stranger) == []  # another start time: the pid is not the one we started
        os.kill(child, 9)
    finally:
        parent.kill()
        parent.wait()


def _start_one(px4_dir: Path, run_dir: Path, monkeypatch: pytest.MonkeyPatch, fake: str) -> Path:
    """One fake PX4 started with ``fake`` set; the file its child's pid is written to."""
    monkeypatch.setenv(fake, "1")
    assert px4_sitl.main(["start", "-n", "1", "--px4-dir", str(px4_dir), "--run-dir", str(run_dir)]) == 0
    return run_dir / "instance_0" / "child.pid"


def _assert_ends(pid: int, message: str, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while _running(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _running(pid), message


def _running(pid: int) -> bool:
    """Alive and not a zombie (a killed orphan may wait for an init that does not reap it)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state != "Z"
