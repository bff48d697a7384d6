"""A package others can install: the wheel builds from the package's own files (no repository), installs into a
fresh venv, and the command works from any folder with its package data (issue 14, item 8).

Nothing is downloaded: the wheel is built with this venv's setuptools (no build isolation, no index) and installed
with ``--no-deps``; the fresh venv reaches the dependencies through a ``.pth`` file that adds this venv's
site-packages, and drops the repository's ``src`` (the editable install) so only the wheel can be imported.
Marked ``package``: ``-m "not package"`` leaves it out; ``./scripts/test`` runs it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.package


def _run(cmd: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PIP_NO_INDEX"] = "1"  # never ask a registry
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel built from a copy of the package's own files, installed into a fresh venv: its python."""
    try:
        import setuptools  # noqa: F401
        import wheel  # noqa: F401
    except ImportError:
        pytest.skip("setuptools and wheel are needed to build the wheel offline (./scripts/setup installs them)")
    tmp = tmp_path_factory.mktemp("package")
    src = tmp / "source"
    shutil.copytree(
        ROOT / "src" / "itech_arm",
        src / "src" / "itech_arm",
        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"),
    )
    for f in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / f, src / f)
    build = _run(
        [sys.executable, "-m", "pip", "wheel", "--no-index", "--no-deps", "--no-build-isolation", "-w", "dist", "."],
        src,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    (whl,) = (src / "dist").glob("itech_arm-*.whl")
    env = tmp / "venv"
    venv.EnvBuilder(with_pip=False).create(env)
    py = env / "bin" / "python"
    purelib = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp).stdout.strip()
    ours = sysconfig.get_paths()["purelib"]
    repo_src = str(ROOT / "src")
    drop_src = f"sys.path[:] = [p for p in sys.path if not p.startswith({repo_src!r})]"
    Path(purelib, "itech_arm_test_deps.pth").write_text(f"import site, sys; site.addsitedir({ours!r}); {drop_src}\n")
    inst = _run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-compile", str(whl)], tmp
    )
    assert inst.returncode == 0, inst.stdout + inst.stderr
    return py


def test_wheel_carries_license_and_package_data(installed: Path, tmp_path: Path) -> None:
    meta = _run(
        [
            str(installed),
            "-c",
            "import importlib.metadata as m, json; d = m.distribution('itech-arm');"
            "print(json.dumps({'license': d.metadata['License-Expression'], 'files': [str(f) for f in d.files]}))",
        ],
        tmp_path,
    )
    assert meta.returncode == 0, meta.stderr
    info = json.loads(meta.stdout)
    assert info["license"] == "BSD-3-Clause"
    assert any(f.endswith("licenses/LICENSE") for f in info["files"])
    assert "itech_arm/model/itech_arm.toml" in info["files"] and "itech_arm/py.typed" in info["files"]
    assert "itech_arm/dynamics/native/rnea.cpp" in info["files"]  # (Pinocchio's C++ RNEA, built on first use)
    lic = (ROOT / "LICENSE").read_text()
    assert lic.startswith("BSD 3-Clause License") and "Neither the name of the copyright holder" in lic


def test_installed_command_runs_from_any_folder(installed: Path, tmp_path: Path) -> None:
    cli = installed.parent / "itech-arm"
    where = _run([str(installed), "-c", "import itech_arm; print(itech_arm.__file__)"], tmp_path)
    assert where.stdout.startswith(str(installed.parents[1])), where.stdout + where.stderr  # the wheel, not src/
    model = _run([str(cli), "model", "--json"], tmp_path)
    assert model.returncode == 0, model.stderr
    assert json.loads(model.stdout)["source"] == "itech_arm.toml"  # the description file shipped as package data
    urdf = _run([str(cli), "export", "urdf", "arm.urdf"], tmp_path)
    assert urdf.returncode == 0, urdf.stderr
    assert "<transmission" in (tmp_path / "arm.urdf").read_text()
    text = _run(
        [str(installed), "-c", "from itech_arm.tasks.demonstrations import word; print(len(word('Hi 42!').strokes))"],
        tmp_path,
    )
    assert text.returncode == 0 and text.stdout.strip() == "7", text.stderr  # H, i (2), 4, 2, ! (2)
