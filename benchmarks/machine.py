"""The machine a benchmark ran on, for the header of its table (shared by benchmarks/*.py)."""

from __future__ import annotations

import os
import platform
import subprocess


def machine() -> str:
    """CPU model (lscpu), logical cores, load average and Python version."""
    model = platform.processor() or "unknown CPU"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{model}, {os.cpu_count()} logical cores, load average {load:.2f}, "
            f"Python {platform.python_version()}")
