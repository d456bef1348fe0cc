"""The machine a benchmark ran on, recorded beside its numbers (shared by the scripts here)."""

from __future__ import annotations

import os
import platform
import sys


def machine_info() -> dict:
    """Cores, platform, Python and the load average when the numbers were taken."""
    return {
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "load_average": os.getloadavg(),
    }
