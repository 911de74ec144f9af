"""Figures from flight logs: every shipped mission gets its plots, and the plots show what the flight did."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from swarmctl.cli import main
from swarmctl.report.flight_data import collisions_from_ticks, read_log, step_spans
from swarmctl.report.log import FlightLog
from swarmctl.report.plot import FIGURE_KINDS, plot_log

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = sorted((ROOT / "missions").glob("*.yaml"))
FIGURES = ("trajectories", "vehicle-uav1", "formation", "disturbance")


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every mission flown once at --speed max with --log and --plot; name -> log directory."""
    root = tmp_path_factory.mktemp("flights")
    logs = {}
    for mission in MISSIONS:
        log = root / mission.stem
        code = main(["fly", str(mission), "--speed", "max", "--quiet", "--log", str(log), "--plot"])
        assert code == 0, mission.name
        logs[mission.stem] = log
    return logs


def test_there_are_missions_to_plot():
    assert len(MISSIONS) >= 5


@pytest.mark.parametrize("mission", [m.stem for m in MISSIONS])
def test_fly_plot_draws_every_figure_and_none_is_blank(flown, mission):
    log = flown[mission]
    for stem in FIGURES:
        assert (log / f"{stem}.svg").stat().st_size > 5000
        image = imread(log / f"{stem}.png")
        height, width = image.shape[:2]
        assert width >= 600 and height >= 500
        gray = image[..., :3].mean(axis=2)
        # A blank (or single-colour) canvas has no spread; a figure with axes, lines and text has plenty.
        assert gray.std() > 0.05, f"{stem}.png of {mission} looks blank"
        assert (gray < 0.5).mean() > 0.002, f"{stem}.png of {mission} has almost nothing dark on it"


def test_wedge_to_column_pair_shows_the_collision_only_without_repulsion(flown, tmp_path):
    without = plot_log(flown["fig11-wedge-to-column"], tmp_path / "11", kinds=("trajectories",))
    with_repulsion = plot_log(
        flown["fig12-wedge-to-column-repulsion"], tmp_path / "12", kinds=("trajectories",)
    )
    assert with_repulsion.collisions == ()
    assert len(without.collisions) == 1
    marker = without.collisions[0]
    assert set(marker.vehicles) == {"uav1", "uav2"}
    assert marker.distance_m < 1.0  # the collision distance of the mission
    (ea, na), (eb, nb) = marker.positions_en
    # The circles are drawn where the pair was: their centres are (horizontally) at most the 3-D distance apart.
    assert math.hypot(ea - eb, na - nb) <= marker.distance_m + 1e-9
    # ... and at the closest approach: no tick of the log has the pair closer.
    data = read_log(flown["fig11-wedge-to-column"])
    a, b = data.names.index("uav1"), data.names.index("uav2")
    closest = np.nanmin(np.linalg.norm(data.position[:, a] - data.position[:, b], axis=1))
    assert marker.distance_m == pytest.approx(closest, abs=1e-9)


def test_disturbance_reference_is_the_missions_wind_when_known(flown, tmp_path):
    report = plot_log(flown["wind-gusts"], tmp_path, kinds=("disturbance",))
    assert report.wind_reference == (0.0, 1.0, 0.0)
    # The ESO's estimate (east axis) settles on the wind: the reference drawn is the right one to compare with.
    data = read_log(flown["wind-gusts"])
    holding = (data.t > 15.0) & (data.t < 35.0)
    assert np.nanmean(data.disturbance[holding, :, 1]) == pytest.approx(1.0, abs=0.15)
    info = json.loads((flown["wind-gusts"] / "mission.json").read_text())
    assert info["wind_mean"] == [0.0, 1.0, 0.0] and info["collision_distance_m"] == 1.0


def test_steps_are_shaded_from_the_step_events(flown, tmp_path):
    report = plot_log(flown["fig11-wedge-to-column"], tmp_path, kinds=("formation",))
    spans = step_spans(read_log(flown["fig11-wedge-to-column"]))
    # 8 steps; the two formation steps return at once and share the span of the hold after them.
    assert [s.number for s in spans] == [1, 3, 4, 6, 7, 8]
    assert spans[1].label.startswith("2 wedge formation + 3 hold until settled")
    assert report.steps_shaded == len(
        [s for s in spans if s.t_end > read_log(flown["fig11-wedge-to-column"]).t[0]]
    )


def _write_log(directory: Path, positions: list[list[list[float]]], events: bool = True) -> None:
    """A log of 2 vehicles: positions[tick][vehicle] = (x, y, z); desired = (0, 0, -5) for both."""
    log = FlightLog(directory, ["a", "b"])
    zeros = np.zeros((2, 3))
    for k, p in enumerate(positions):
        log.tick(0.1 * k, 2, np.array(p), zeros, np.array([[0.0, 0.0, -5.0]] * 2), zeros + k, zeros, zeros)
    log.close()
    if not events:
        (directory / "events.csv").unlink()


def test_read_log_gives_the_arrays_written(tmp_path):
    positions = [[[0, 0, -5], [3, 4, -5]], [[0, 1, -5], [0, 1.5, -5]], [[0, 2, -5], [0, 2.5, -5]]]
    _write_log(tmp_path, positions)
    data = read_log(tmp_path)
    assert data.names == ("a", "b")
    np.testing.assert_allclose(data.t, [0.0, 0.1, 0.2])
    np.testing.assert_allclose(data.position, positions)
    np.testing.assert_allclose(data.command[:, :, 0], [[0, 0], [1, 1], [2, 2]])
    assert data.step.tolist() == [2, 2, 2]
    np.testing.assert_allclose(data.slot_error, [[0, 5], [1, 1.5], [2, 2.5]])
    np.testing.assert_allclose(data.min_separation(), [5.0, 0.5, 0.5])


def test_collisions_are_recomputed_from_the_ticks_without_events(tmp_path):
    # a-b: 5 m, then 0.5 m twice (one encounter), then 3 m apart, then 0.2 m (a second encounter).
    positions = [
        [[0, 0, -5], [5, 0, -5]],
        [[0, 0, -5], [0.5, 0, -5]],
        [[0, 0, -5], [0.5, 0, -5]],
        [[0, 0, -5], [3, 0, -5]],
        [[0, 0, -5], [0.2, 0, -5]],
    ]
    _write_log(tmp_path, positions, events=False)
    data = read_log(tmp_path)
    assert not data.has_events
    events = collisions_from_ticks(data, 1.0)
    assert [(e.t_s, e.vehicles) for e in events] == [(0.1, ("a", "b")), (0.4, ("a", "b"))]
    report = plot_log(tmp_path, tmp_path / "out", kinds=("trajectories",))
    assert [round(m.distance_m, 6) for m in report.collisions] == [0.5, 0.2]
    # No wind known for a bare log: nothing to draw a reference from.
    assert plot_log(tmp_path, tmp_path / "out", kinds=("disturbance",)).wind_reference is None


def test_a_cut_off_last_tick_leaves_nan_not_garbage(tmp_path):
    _write_log(tmp_path, [[[0, 0, -5], [3, 0, -5]], [[1, 0, -5], [3, 1, -5]]])
    lines = (tmp_path / "ticks.csv").read_text().splitlines()
    (tmp_path / "ticks.csv").write_text("\n".join(lines[:-1]) + "\n")  # vehicle b's last row is lost
    data = read_log(tmp_path)
    np.testing.assert_allclose(data.position[1, 0], [1, 0, -5])
    assert np.isnan(data.position[1, 1]).all()
    assert set(FIGURE_KINDS) == {"trajectories", "vehicle", "formation", "disturbance"}
    assert len(plot_log(tmp_path).files) == 8  # two formats of four figures, NaN and all


def test_plot_command_line(flown, tmp_path, capsys):
    out = tmp_path / "figures"
    assert main(["plot", str(flown["tour"]), "--out", str(out), "--vehicle", "uav3"]) == 0
    assert (out / "vehicle-uav3.png").is_file() and (out / "trajectories.svg").is_file()
    assert "collisions marked: 0" in capsys.readouterr().out
    assert main(["plot", str(flown["tour"]), "--vehicle", "uav9"]) == 2
    assert "uav9" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "nothing-here")]) == 2
    assert main(["fly", str(MISSIONS[0]), "--speed", "max", "--plot"]) == 2
    assert "--log" in capsys.readouterr().err
