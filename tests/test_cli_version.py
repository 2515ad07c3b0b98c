"""The version: one source (capsule_fem.__version__, read statically by setuptools from
pyproject.toml's ``[tool.setuptools.dynamic]``), printed by both command-line entry points."""
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import capsule_fem

ROOT = Path(__file__).resolve().parents[1]


def _tomllib():
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    return tomllib


def test_installed_metadata_version_is_the_package_version():
    # the installed distribution's metadata was built from capsule_fem.__version__
    assert importlib.metadata.version("capsule-fem") == capsule_fem.__version__
    assert re.fullmatch(r"\d+\.\d+\.\d+(\S*)", capsule_fem.__version__)


def test_pyproject_takes_the_version_from_the_package_only():
    meta = _tomllib().loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in meta["project"] and "version" in meta["project"]["dynamic"]
    assert meta["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "capsule_fem.__version__"}
    # setuptools reads the attribute statically (ast) when it is a plain literal assignment
    assert re.search(r'^__version__ = "[^"]+"$', (ROOT / "capsule_fem" / "__init__.py").read_text(), re.M)


def _version_out(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT,
                       env={**os.environ, "PYTHONWARNINGS": "error::DeprecationWarning"})
    assert p.returncode == 0, p.stderr
    return p.stdout.strip()


def test_python_m_capsule_fem_version():
    assert _version_out([sys.executable, "-m", "capsule_fem", "--version"]) == f"capsule-fem {capsule_fem.__version__}"


def test_console_script_version():
    exe = Path(sys.executable).with_name("capsule-fem")
    if not exe.is_file():
        exe = shutil.which("capsule-fem")
    if exe is None:
        pytest.skip("CONSOLE SCRIPT NOT TESTED: no capsule-fem executable beside this Python or on PATH "
                    "(the package is not installed with its entry points)")
    assert _version_out([str(exe), "--version"]) == f"capsule-fem {capsule_fem.__version__}"
