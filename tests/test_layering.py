"""Imports go one way: app → scenes → controllers (style.md 9)."""

import subprocess
import sys

import pytest

FORBIDDEN = {
    "controllers": ("mujoco", "viser", "fastapi", "uvicorn", "scenes", "app"),
    "scenes": ("viser", "fastapi", "uvicorn", "app"),
}


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_does_not_import_upper_layers(package: str) -> None:
    code = (
        "import importlib, pkgutil, sys\n"
        f"import {package}\n"
        f"for m in pkgutil.walk_packages({package}.__path__, '{package}.'):\n"
        "    importlib.import_module(m.name)\n"
        f"bad = [m for m in {FORBIDDEN[package]!r} if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"{package} imports {out.stdout.strip()}"
