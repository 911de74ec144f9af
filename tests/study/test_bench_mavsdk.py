"""swarmctl bench --mavsdk-scale: a flight over MAVSDK against swarmctl sim, with its loop, latency and CPU."""

from __future__ import annotations

import pytest

from swarmctl.cli import main
from swarmctl.errors import ConfigError
from swarmctl.study.bench import mavsdk_flight, parse_scale_sizes


def test_sizes_are_parsed_or_refused_in_one_line() -> None:
    assert parse_scale_sizes("10@50,100@20") == [(10, 50.0), (100, 20.0)]
    for bad in ("10", "0@20", "10@0.5", "x@y", "10@50,"):
        with pytest.raises(ConfigError, match="allowed: N@HZ with 1 <= N <= 250"):
            parse_scale_sizes(bad)


def test_a_bad_size_on_the_command_line_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--mavsdk-scale", "300@20"]) == 2
    assert "--mavsdk-scale: '300@20': allowed" in capsys.readouterr().err


def test_a_short_flight_reports_its_loop_latency_and_cpu() -> None:
    row = mavsdk_flight(2, 20.0, 2.0)
    assert row["outcome"] == "completed" and "error" not in row, row
    assert row["ticks"] > 20 and row["overruns"] >= 0
    # from a sample's arrival to its setpoint leaving: at least nothing, at most a loop period and a telemetry
    # period or so (well under a second even on a busy machine)
    assert 0.0 <= row["latency_p50_ms"] <= row["latency_p99_ms"] < 1000.0
    assert 0.0 < row["ground_station_core_pct"] < 200.0 and 0.0 < row["sim_core_pct"] < 200.0
