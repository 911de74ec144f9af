"""The shell on a terminal (a pseudo-terminal, in real time) and interrupted by SIGINT through a pipe."""

from __future__ import annotations

import csv
import fcntl
import json
import os
import pty
import queue
import re
import select
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CPR_REQUEST = b"\x1b[6n"


class Terminal:
    """A child process on a pseudo-terminal; answers cursor-position requests as a real terminal does."""

    def __init__(self, args: list[str], tmp_path: Path) -> None:
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 160, 0, 0))
        env = dict(os.environ, TERM="xterm", SWARMCTL_HISTORY=str(tmp_path / "history"), HOME=str(tmp_path))
        # The pseudo-terminal becomes the child's controlling terminal, as a real one is: while prompt_toolkit
        # prints a message above the prompt the terminal is briefly in cooked mode, where Ctrl-C is SIGINT.
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "swarmctl", *args], stdin=slave, stdout=slave, stderr=slave, env=env, cwd=ROOT,
            start_new_session=True,
            preexec_fn=lambda: fcntl.ioctl(0, termios.TIOCSCTTY, 0),  # noqa: PLW1509 (TIOCSCTTY must run in the child)
        )
        os.close(slave)
        self.master = master
        self.output = b""

    def _pump(self, timeout_s: float) -> None:
        ready, _, _ = select.select([self.master], [], [], timeout_s)
        if ready:
            try:
                chunk = os.read(self.master, 1 << 16)
            except OSError:  # the child has gone
                return
            self.output += chunk
            for _ in range(chunk.count(CPR_REQUEST)):
                os.write(self.master, b"\x1b[10;1R")

    def expect(self, pattern: bytes, timeout_s: float = 40.0, start: int = 0) -> re.Match[bytes]:
        deadline = time.monotonic() + timeout_s
        while True:
            found = re.search(pattern, self.output[start:])
            if found:
                return found
            assert time.monotonic() < deadline, f"no {pattern!r} in {self.output[-2000:]!r}"
            self._pump(0.1)

    def idle(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self._pump(0.05)

    def type(self, text: str) -> int:
        """Type a line; returns the output offset from which its answer is to be looked for."""
        mark = len(self.output)
        os.write(self.master, text.encode() + b"\r")
        return mark

    def wait(self, timeout_s: float = 60.0) -> int:
        deadline = time.monotonic() + timeout_s
        while self.proc.poll() is None:
            assert time.monotonic() < deadline, "the shell did not exit"
            self._pump(0.05)
        self._pump(0.05)
        os.close(self.master)
        return self.proc.returncode


def ticks_in(output: bytes, start: int) -> int:
    found = re.search(rb"loop: (\d+) ticks", output[start:])
    assert found, output[start:]
    return int(found.group(1))


def test_interactive_prompt_on_a_terminal(tmp_path):
    summary = tmp_path / "summary.json"
    term = Terminal(["shell", "--vehicles", "4", "--summary", str(summary), "--log", str(tmp_path / "log")], tmp_path)
    term.expect(rb"swarm>")
    term.expect(rb"formation none \| settled no")  # the live status bar under the prompt
    mark = term.type("takeoff")
    term.expect(rb"airborne: every vehicle holds at 5 m", start=mark)
    mark = term.type("formation wege")
    term.expect(rb"error: formation: 'wege' is not a formation \(did you mean 'wedge'\?\)", start=mark)
    mark = term.type("formation wedge")
    term.expect(rb"step 2/2 wedge formation, spacing 3 m", start=mark)
    term.expect(rb"formation wedge \| settled", start=mark)  # the status bar follows the formation
    mark = term.type("status")
    term.expect(rb"loop: \d+ ticks", start=mark)
    first = ticks_in(term.output, mark)
    term.idle(1.5)  # nothing typed: the shell waits at the prompt
    mark = term.type("status")
    term.expect(rb"loop: \d+ ticks", start=mark)
    second = ticks_in(term.output, mark)
    assert second > first  # the control loop kept ticking while the prompt waited for input
    assert re.search(rb"uav4\s+OFFBOARD\s+yes", term.output[mark:])
    mark = term.type("land")
    term.expect(rb"landed", start=mark, timeout_s=60)
    term.type("quit")
    assert term.wait() == 0
    result = json.loads(summary.read_text())
    assert result["outcome"] == "completed" and result["all_landed"] is True and result["collisions"] == 0
    assert (tmp_path / "history").read_text().count("formation wedge") == 1  # history kept in the file


def test_ctrl_c_at_the_prompt_lands_and_exits_130(tmp_path):
    summary = tmp_path / "summary.json"
    term = Terminal(["shell", "--vehicles", "3", "--summary", str(summary)], tmp_path)
    term.expect(rb"swarm>")
    mark = term.type("takeoff 3")
    term.expect(rb"airborne", start=mark)
    os.write(term.master, b"\x03")
    term.expect(rb"interrupted by SIGINT: landing every vehicle")
    assert term.wait() == 130
    result = json.loads(summary.read_text())
    assert result["outcome"] == "interrupted" and result["all_landed"] is True


def _reader(stream, lines: queue.Queue) -> None:
    for line in stream:
        lines.put(line.rstrip("\n"))


def _next_match(lines: queue.Queue, pattern: str, timeout_s: float = 60.0) -> re.Match[str]:
    deadline = time.monotonic() + timeout_s
    while True:
        line = lines.get(timeout=max(0.01, deadline - time.monotonic()))
        found = re.search(pattern, line)
        if found:
            return found


def test_sigint_during_flight_lands_exits_130_and_completes_the_log(tmp_path):
    log = tmp_path / "log"
    summary = tmp_path / "summary.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarmctl", "shell", "--vehicles", "4", "--speed", "20", "--log", str(log),
         "--summary", str(summary)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_reader, args=(proc.stdout, lines), daemon=True).start()
    try:
        proc.stdin.write("takeoff\nformation wedge\nstatus\n")
        proc.stdin.flush()
        first = int(_next_match(lines, r"^loop: (\d+) ticks").group(1))
        time.sleep(0.5)  # the pipe stays open and silent: the shell waits for the next line
        proc.stdin.write("status\n")
        proc.stdin.flush()
        second = int(_next_match(lines, r"^loop: (\d+) ticks").group(1))
        assert second > first
        proc.send_signal(signal.SIGINT)
        _next_match(lines, r"interrupted by SIGINT: landing every vehicle")
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
    result = json.loads(summary.read_text())
    assert result["outcome"] == "interrupted" and result["error"] == "interrupted by SIGINT"
    assert result["all_landed"] is True
    with open(log / "events.csv", newline="") as f:
        kinds = [row["kind"] for row in csv.DictReader(f)]
    assert kinds.index("end") < kinds.index("secure")
    with open(log / "ticks.csv", newline="") as f:
        rows = sum(1 for _ in csv.DictReader(f))
    assert rows == result["loop"]["ticks"] * 4  # every tick up to the last is in the log
