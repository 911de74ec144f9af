"""The one-line description of the machine that the study reports quote (CPU, cores, OS, Python, numpy)."""

from __future__ import annotations

import contextlib
import os
import platform
from pathlib import Path

import numpy as np

__all__ = ["machine_text"]


def machine_text() -> str:
    cpu = platform.processor() or "unknown CPU"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return (
        f"{cpu}, {os.cpu_count()} logical CPUs; {platform.system()} {platform.release()}; "
        f"Python {platform.python_version()}, numpy {np.__version__}"
    )
