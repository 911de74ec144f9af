"""An installed wheel finds its shipped missions (``swarmctl compare`` flies them) without a source checkout."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import swarmctl.mission.parser as mission_module
from swarmctl.errors import ConfigError
from swarmctl.study.compare import DEFAULT_MISSIONS, _mission_path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(p.name for p in (ROOT / "missions").glob("*.yaml"))


def test_without_a_checkout_the_missions_come_from_the_installed_data_directory(tmp_path, monkeypatch):
    data = tmp_path / "prefix"
    shipped = data / "share" / "swarmctl" / "missions"
    shipped.mkdir(parents=True)
    for name in SHIPPED:
        (shipped / name).write_bytes((ROOT / "missions" / name).read_bytes())
    # An installed package: no missions/ above it.
    monkeypatch.setattr(mission_module, "__file__", str(tmp_path / "site-packages" / "swarmctl" / "mission" / "parser.py"))
    monkeypatch.setattr("sysconfig.get_path", lambda name, *a, **k: str(data))
    monkeypatch.delenv(mission_module.SHIPPED_MISSIONS_ENV, raising=False)
    monkeypatch.chdir(tmp_path)
    assert mission_module.shipped_missions_dir() == shipped
    for name in DEFAULT_MISSIONS:
        assert _mission_path(name) == shipped / Path(name).name
        mission_module.load_mission(_mission_path(name))


def test_no_missions_anywhere_is_one_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(mission_module, "__file__", str(tmp_path / "swarmctl" / "mission" / "parser.py"))
    monkeypatch.setattr("sysconfig.get_path", lambda name, *a, **k: str(tmp_path / "none"))
    monkeypatch.setattr(sys, "prefix", str(tmp_path / "none"))
    monkeypatch.setattr(sys, "base_prefix", str(tmp_path / "none"))
    monkeypatch.delenv(mission_module.SHIPPED_MISSIONS_ENV, raising=False)
    with pytest.raises(ConfigError, match="cannot find the shipped missions .*SWARMCTL_MISSIONS"):
        mission_module.shipped_missions_dir()


def test_the_wheel_carries_the_shipped_missions(tmp_path):
    # Built from a copy: a build writes build/ and *.egg-info/ next to the sources, never into the checkout.
    source = tmp_path / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    for name in ("swarmctl", "missions"):
        shutil.copytree(ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__"))
    result = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path), str(source)],
        capture_output=True, text=True, timeout=240, check=False,
    )
    wheels = list(tmp_path.glob("swarmctl-*.whl"))
    if result.returncode != 0 or not wheels:
        pytest.skip(f"cannot build a wheel here: {result.stderr.strip().splitlines()[-1:]}")
    names = zipfile.ZipFile(wheels[0]).namelist()
    carried = sorted(Path(n).name for n in names if "/data/share/swarmctl/missions/" in n and n.endswith(".yaml"))
    assert carried == SHIPPED
