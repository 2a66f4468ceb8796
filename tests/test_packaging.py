"""The source distribution is the whole project (issue 2's foundation): the packages
plus the tests, the launch configs, the benchmarks and the set-up that runs them."""

import subprocess
import sys
import tarfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUILD = "import sys; from setuptools import build_meta; print(build_meta.build_sdist(sys.argv[1]))"


def test_the_sdist_holds_the_packages_tests_launch_configs_and_benchmarks(
    tmp_path: Path,
) -> None:
    done = subprocess.run([sys.executable, "-c", BUILD, str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    name = done.stdout.strip().splitlines()[-1]
    with tarfile.open(tmp_path / name) as sdist:
        members = {m.split("/", 1)[1] for m in sdist.getnames() if "/" in m}
    for required in (
        "pyproject.toml", "Makefile", "README.md", ".ci/run", "MANIFEST.in",
        "estimation/fusion/hs_ci.py", "field/cli.py", "drivers/__init__.py",
        "bridge/__init__.py", "sim_hw/__main__.py", "estimation/py.typed",
        "launch_configs/sim_default.yaml", "launch_configs/husky1.yaml",
        "tests/test_packaging.py", "tests/estimation/test_fusion_ci.py",
        "benchmarks/fusion_accuracy.py", "benchmarks/results/fusion_accuracy.md",
        "scripts/apt.sh", "deploy/systemd", "docs/DEVIATIONS.md",
    ):
        assert required in members or any(m.startswith(required + "/") for m in members), required
    assert not [m for m in members if "__pycache__" in m or m.endswith(".pyc")]
