"""What every real-browser test shares: Debian's headless Chromium, its flags, where
screenshots go, and the loud skip when Chromium is missing (``apt-get install chromium``;
``.ci/run`` installs it)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

CHROMIUM = os.environ.get("MOTIONLAB_CHROMIUM", "/usr/bin/chromium")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ARTIFACTS = Path(__file__).parent / "artifacts"  # git-ignored; look at them


def require_chromium() -> None:
    """Skip the calling test module, loudly, when there is no Chromium."""
    if not Path(CHROMIUM).exists():
        msg = f"*** BROWSER TESTS SKIPPED: no Chromium at {CHROMIUM} (apt-get install chromium) ***"
        print(f"\n{msg}\n", file=sys.stderr)
        pytest.skip(msg, allow_module_level=True)
