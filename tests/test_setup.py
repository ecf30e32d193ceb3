"""The set-up installs what was tested: the lock requirements/lock.txt, which .ci/run's test command installs."""

import configparser
import importlib.metadata
import importlib.util
import json
import pathlib
import re
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements" / "lock.txt"
# Written by scripts/setup_env.sh into the environment it installs.
MARKER = pathlib.Path(sys.prefix) / "sb3_adama_install.json"


def normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, sep, version = line.partition("==")
            assert sep, f"every line of the lock pins one version with ==, not {line!r}"
            pins[normalise(name)] = version.strip()
    return pins


def requirement_names(text: str) -> list[str]:
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return [normalise(re.split(r"[<>=!~\[; ]", line, maxsplit=1)[0]) for line in lines]


def test_the_lock_pins_every_requirement_and_torch_as_the_readme_installs_it():
    pins = read_lock()
    setup = configparser.ConfigParser()
    setup.read(ROOT / "setup.cfg")
    required = requirement_names(setup["options"]["install_requires"])
    for extra in setup["options.extras_require"]:
        required += requirement_names(setup["options.extras_require"][extra])
    assert sorted(set(required) - set(pins)) == []
    # The CPU build on local disk is asked for as torch==2.13.0 (its local label +cpu is not on PyPI's index).
    assert pins["torch"] == "2.13.0"
    for tool in ("pip", "setuptools"):  # the installer and the build backend are locked too
        assert tool in pins


def test_ci_runs_the_readmes_test_command_with_the_lock():
    readme = (ROOT / "README.md").read_text()
    assert "bash scripts/test.sh" in readme
    assert re.search(r"^bash scripts/test\.sh\b", (ROOT / ".ci" / "run").read_text(), re.MULTILINE)
    test_sh = (ROOT / "scripts" / "test.sh").read_text()
    assert re.search(r"^bash scripts/setup_env\.sh tests$", test_sh, re.MULTILINE) and "LOCK=" not in test_sh
    assert 'lock="${LOCK:-requirements/lock.txt}"' in (ROOT / "scripts" / "setup_env.sh").read_text()


def test_this_environment_is_exactly_the_lock():
    if not MARKER.is_file():
        pytest.skip(f"{sys.prefix} was not set up by scripts/setup_env.sh")
    marker = json.loads(MARKER.read_text())
    if marker["lock"] is None:
        pytest.skip("set up with the newest releases (scripts/test_latest.sh), not the lock")
    if (ROOT / marker["lock"]).resolve() != LOCK.resolve():
        pytest.skip(f"set up from the constraints {marker['lock']}, not the lock (LOCK= of scripts/setup_env.sh)")
    pins = read_lock()
    installed = {}
    for distribution in importlib.metadata.distributions():
        name = normalise(distribution.metadata["Name"])
        if name != "sb3-adama":
            installed[name] = distribution.version.split("+")[0]
    if marker["extras"] == "tests":
        # The lock is this very set: nothing missing, nothing extra.
        assert sorted(set(pins) - set(installed)) == [] and sorted(set(installed) - set(pins)) == []
    differing = {name: (version, pins.get(name)) for name, version in installed.items() if pins.get(name) != version}
    assert differing == {}, "installed version, locked version"


def test_the_readmes_first_example_runs(tmp_path, monkeypatch):
    import pettingzoo

    if not hasattr(pettingzoo, "parallel_registry") or importlib.util.find_spec("mpe2.simple_spread_v4") is None:
        pytest.skip("the README's example names mpe/simple_spread-v4, which PettingZoo 1.28 with mpe2 1.2 registers")
    code = re.search(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.DOTALL).group(1)
    assert "model.learn(200_000" in code
    code = code.replace("model.learn(200_000", "model.learn(300").replace("verbose=1", "verbose=0, learning_starts=100")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["action"].shape == namespace["env"].action_space.shape
    assert (tmp_path / "maddpg_spread.zip").is_file() and any((tmp_path / "runs" / "spread").rglob("events.out.*"))


def test_an_installed_package_holds_the_zoo_configs(tmp_path):
    # A plain `pip install` (no checkout beside it): the configs come with the package, Table 2 is read from them.
    import shutil
    import subprocess
    import zipfile

    # Built from a copy, so that the build leaves nothing in the checkout.
    source = tmp_path / "source"
    shutil.copytree(ROOT, source, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", ".venv*", "runs", "build", "*.egg-info", "__pycache__", "docs", "benchmarks", "notebooks"))
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path),
         str(source)], capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr
    (wheel,) = tmp_path.glob("sb3_adama-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"sb3_adama/zoo_configs/maddpg.yml", "sb3_adama/zoo_configs/dop.yml"} <= names
    assert (ROOT / "zoo_configs").resolve() == ROOT / "sb3_adama" / "zoo_configs"  # the repository's path links there
