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
    row = mavsdk_flight(2, 20.0, 6.0)
    assert row["outcome"] == "completed" and "error" not in row, row
    assert row["ticks"] > 20 and row["overruns"] >= 0
    # from a sample's arrival to its setpoint leaving: at least nothing, at most a loop period and a telemetry
    # period or so (well under a second even on a busy machine)
    assert 0.0 <= row["latency_p50_ms"] <= row["latency_p99_ms"] < 1000.0
    assert 0.0 < row["ground_station_core_pct"] < 200.0 and 0.0 < row["sim_core_pct"] < 200.0
    # what the flight did, beside what it cost: a completed flight may still have collided or not settled
    assert row["formations"] == 1 and row["formations_settled"] == 1
    assert row["collisions"] == 0 and row["min_separation_m"] > 1.0


def test_results_puts_what_was_printed_into_its_own_section_of_results_md(
    tmp_path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from swarmctl.study import bench

    (tmp_path / "results.md").write_text("# Results\n\nBy hand.\n")
    printed_rows: list[str] = []

    def rows(sizes: list[tuple[int, float]]) -> list[dict[str, object]]:
        line = f"   {sizes[0][0]} vehicles, run {len(printed_rows) + 1}"
        printed_rows.append(line)
        print(line)
        return [{"vehicles": sizes[0][0]}]

    monkeypatch.setattr(bench, "mavsdk_scale_rows", rows)
    for _ in range(2):  # written again: replaced, not appended
        assert main(["bench", "--mavsdk-scale", "7@20", "--results", str(tmp_path)]) == 0
    text = (tmp_path / "results.md").read_text()
    assert text.startswith("# Results\n\nBy hand.\n")
    assert text.count(bench.SCALE_BEGIN) == 1 and text.count(bench.SCALE_END) == 1
    section = text.split(bench.SCALE_BEGIN, 1)[1].split(bench.SCALE_END, 1)[0]
    assert "`swarmctl bench --mavsdk-scale 7@20 --results docs/` on " in section
    assert "   7 vehicles, run 2\n```" in section and "run 1" not in section
    out = capsys.readouterr().out
    assert "   7 vehicles, run 1" in out and f"wrote {tmp_path / 'results.md'}" in out  # still printed


def test_a_results_folder_that_is_not_there_is_one_line_before_anything_runs(
    tmp_path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from swarmctl.study import bench

    monkeypatch.setattr(bench, "mavsdk_scale_rows", lambda sizes: pytest.fail("the bench ran"))
    assert main(["bench", "--mavsdk-scale", "7@20", "--results", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err == f"swarmctl: --results {tmp_path / 'missing'}: not a directory (give the folder of results.md, e.g. docs/)\n"
