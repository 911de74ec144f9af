"""Every malformed mission in the corpus is refused with one line: ``<file>:<line>: <problem>; allowed: ...``.

Each corpus file states on its first line what it must produce: ``# expect: <line>: <fragment>``. A second line
``# connections: N`` gives the number of connections the mission is validated against.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from swarmctl.errors import MissionError
from swarmctl.mission import load_mission, validate_command

CORPUS = Path(__file__).parent / "malformed"
CORPUS_FILES = sorted(CORPUS.glob("*.yaml"))
EXPECT = re.compile(rb"^# expect: (\d+): (.+)$")
CONNECTIONS = re.compile(rb"^# connections: (\d+)$")


def expectation(path: Path) -> tuple[int, str, int | None]:
    lines = path.read_bytes().split(b"\n")
    match = EXPECT.match(lines[0])
    assert match, f"{path.name}: the first line must be '# expect: <line>: <fragment>'"
    connections = CONNECTIONS.match(lines[1]) if len(lines) > 1 else None
    return int(match[1]), match[2].decode(), int(connections[1]) if connections else None


def test_the_corpus_is_large_enough() -> None:
    assert len(CORPUS_FILES) >= 30


@pytest.mark.parametrize("path", CORPUS_FILES, ids=lambda p: p.stem)
def test_malformed_mission_gives_one_line_at_the_expected_line(path: Path) -> None:
    line, fragment, connections = expectation(path)
    with pytest.raises(MissionError) as caught:
        load_mission(path, vehicles_available=connections)
    message = str(caught.value)
    assert "\n" not in message and "\r" not in message
    assert message.startswith(f"{path}:{line}: "), message
    assert fragment in message, message
    # The second half always says what would have been accepted.
    assert "; allowed: " in message, message
    assert caught.value.exit_code == 2


@pytest.mark.parametrize("path", CORPUS_FILES, ids=lambda p: p.stem)
def test_validate_command_prints_the_line_and_returns_2(
    path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    line, fragment, connections = expectation(path)
    assert validate_command(str(path), vehicles_available=connections) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1 and err.endswith("\n")
    assert err.startswith(f"{path}:{line}: ") and fragment in err
    assert "Traceback" not in err
