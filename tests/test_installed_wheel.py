"""The built wheel works on its own: installed into a fresh venv, run from a directory outside the repository.

The venv borrows the test interpreter's dependencies through a ``.pth`` line (a plain directory on ``sys.path``,
so that directory's own ``.pth`` files, among them an editable install of this project, are not run); the
package itself must come from the wheel.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]
# Generated or local paths that are no input of the build (the build runs on a copy, so that no stale
# build/ of the checkout leaks into the wheel and none is left behind).
NOT_BUILD_INPUTS = (".git", ".venv", "build", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis",
                    "outputs", "multirun", "runs")
SUBPROCESS_TIMEOUT_S = 300  # one smoke run takes seconds; this only stops a hung command


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """Runs ``args`` in ``cwd`` without ``PYTHONPATH`` (the checkout must not be importable); fails loudly."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(OMP_NUM_THREADS="1", MPLBACKEND="Agg", PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1")
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT_S)
    if proc.returncode != 0:
        raise AssertionError(f"{args} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return proc


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel of the current source tree, built from a copy of it."""
    source = tmp_path_factory.mktemp("source") / "flock_torchrl"
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(*NOT_BUILD_INPUTS))
    out = tmp_path_factory.mktemp("wheel")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
          "-w", str(out), str(source)], cwd=out)
    (built,) = out.glob("flock_torchrl-*.whl")
    return built


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh venv holding only the wheel; the dependencies are the test interpreter's."""
    root = tmp_path_factory.mktemp("venv")
    _run([sys.executable, "-m", "venv", "--without-pip", str(root)], cwd=root)
    python = root / "bin" / "python"
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=root).stdout.strip())
    deps = dict.fromkeys(sysconfig.get_paths()[key] for key in ("purelib", "platlib"))
    (site / "_test_deps.pth").write_text("".join(f"{path}\n" for path in deps))
    _run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", "--no-compile",
          "-q", str(wheel)], cwd=root)
    return root


def test_wheel_ships_every_module_config_and_pretrained_policy(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {f"flock_torchrl/conf/{p.relative_to(REPO / 'conf').as_posix()}" for p in (REPO / "conf").rglob("*.yaml")}
    expected |= {p.relative_to(REPO).as_posix() for p in (REPO / "flock_torchrl").rglob("*.py")}
    expected |= {p.relative_to(REPO).as_posix() for pattern in ("*.pt", "*.yaml")
                 for p in (REPO / "flock_torchrl" / "pretrained").glob(pattern)}
    assert "flock_torchrl/conf/config.yaml" in expected and "flock_torchrl/conf/experiment/smoke.yaml" in expected
    assert not expected - names, f"missing from the wheel: {sorted(expected - names)}"


def test_the_imported_package_is_the_installed_wheel(venv, tmp_path):
    code = "import flock_torchrl, flock_torchrl.hydra_app as h; print(flock_torchrl.__file__); print(h.CONFIG_PATH)"
    module, config = _run([str(venv / "bin" / "python"), "-c", code], cwd=tmp_path).stdout.split()
    package = venv / "lib"
    assert Path(module).is_relative_to(package), module
    assert Path(config).is_relative_to(package) and Path(config).name == "conf", config


def test_installed_entry_points_train_evaluate_and_report_outside_the_repository(venv, tmp_path):
    bin_dir, run_dir = venv / "bin", tmp_path / "run"
    _run([str(bin_dir / "flock-train"), "experiment=smoke", "train.progress=false", f"hydra.run.dir={run_dir}"],
         cwd=tmp_path)
    assert (run_dir / "checkpoints" / "last.pt").is_file()
    hydra = yaml.safe_load((run_dir / ".hydra" / "hydra.yaml").read_text())["hydra"]
    (main,) = [s for s in hydra["runtime"]["config_sources"] if s["provider"] == "main"]
    assert Path(main["path"]).is_relative_to(venv), main

    eval_out = _run([str(bin_dir / "flock-eval"), "checkpoint=pretrained:static_per_maddpg", "eval.episodes=8",
                     "eval.num_envs=8", "eval.gif=false"], cwd=tmp_path).stdout
    metrics = json.loads(eval_out.strip().splitlines()[-1])
    assert metrics["episodes"] == 8 and metrics["checkpoint"] == "pretrained:static_per_maddpg"
    assert 0.0 <= metrics["success"] <= 1.0

    report_out = _run([str(bin_dir / "flock-report"), str(run_dir), "--out", str(tmp_path / "figures"),
                       "--eval-episodes", "4"], cwd=tmp_path).stdout
    assert (tmp_path / "figures" / "learning_curves_static.png").is_file()
    assert "| static | per_maddpg | 1 |" in report_out
