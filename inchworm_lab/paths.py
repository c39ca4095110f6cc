"""Where outputs go when the user does not say: a working folder outside the checkout.

$INCHWORM_LAB_HOME, else ~/inchworm-lab. Commands that write files by default (a camera
calibration, a session recording) write there, never into the current directory, so running
the README's commands in a clone leaves the clone clean.
"""

from __future__ import annotations

import os
from pathlib import Path


def work_dir() -> Path:
    env = os.environ.get("INCHWORM_LAB_HOME")
    return Path(env) if env else Path.home() / "inchworm-lab"


def default_output(name: str) -> Path:
    """`name` inside the working folder (created on first use)."""
    path = work_dir() / name
    path.parent.mkdir(parents=True, exist_ok=True)
    return path
