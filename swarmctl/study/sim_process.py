"""A ``swarmctl sim`` process for a study flown over MAVSDK: started on a free block of ports, waited for until
it says it is serving, and stopped with a timeout. What it prints is kept in a file, so a start that fails, or
a simulator that dies during a flight, says why instead of showing up as heartbeats that never came."""

from __future__ import annotations

import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Self

from swarmctl.errors import BackendError
from swarmctl.sim.swarm import free_udp_port_block

READY_TIMEOUT_S = 60.0
"""How long a simulator may take to start serving: Python, numpy and pymavlink load slowly on a busy machine."""


class SimProcess:
    """``python -m swarmctl.sim --vehicles N`` on ports ``base_port ... base_port + N - 1`` (``extra_args`` after
    them), its stderr in a temporary file. Use as a context manager, or call :meth:`stop`."""

    def __init__(
        self, vehicles: int, extra_args: Sequence[str] = (), env: Mapping[str, str] | None = None,
        ready_timeout_s: float = READY_TIMEOUT_S,
    ) -> None:
        self.base_port = free_udp_port_block(vehicles, host="0.0.0.0")
        self._output = tempfile.NamedTemporaryFile(prefix="swarmctl-sim-", suffix=".log", delete=False)  # noqa: SIM115
        self.output = Path(self._output.name)
        command = [sys.executable, "-m", "swarmctl.sim", "--vehicles", str(vehicles),
                   "--base-port", str(self.base_port), "--local-base-port", "0", *extra_args]  # fmt: skip
        self.proc = subprocess.Popen(
            command, stdout=subprocess.DEVNULL, stderr=self._output, env=None if env is None else dict(env)
        )
        try:
            self._wait_serving(vehicles, ready_timeout_s)
        except BaseException:
            self.stop()
            raise

    def _wait_serving(self, vehicles: int, timeout_s: float) -> None:
        banner = f"swarmctl sim: {vehicles} vehicle"
        deadline = time.monotonic() + timeout_s
        while banner not in self.output.read_text(errors="replace"):
            if self.proc.poll() is not None:
                raise BackendError(f"swarmctl sim exited with code {self.proc.returncode} before serving: {self.tail()}")
            if time.monotonic() > deadline:
                raise BackendError(f"swarmctl sim did not start serving within {timeout_s:g} s: {self.tail()}")
            time.sleep(0.1)

    def tail(self, lines: int = 3) -> str:
        """The last lines the simulator printed, on one line."""
        text = self.output.read_text(errors="replace").strip().splitlines()
        return " | ".join(text[-lines:]) or "no output"

    def exit_note(self) -> str:
        """``""`` while the simulator runs; else how it ended and what it said last."""
        if self.proc.poll() is None:
            return ""
        return f"swarmctl sim exited with code {self.proc.returncode}: {self.tail()}"

    def stop(self, timeout_s: float = 30.0) -> None:
        """SIGTERM, then kill it if it has not ended within ``timeout_s``; its output file is removed."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._output.close()
        self.output.unlink(missing_ok=True)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.stop()
