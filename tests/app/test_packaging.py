"""What ``pip install handeye-cli`` brings: the installed metadata, and capture without the ``ur`` extra.

The metadata tests read the installed distribution (``importlib.metadata``), so they check
what pip was told, not pyproject.toml's text; after editing the dependencies, reinstall
(``pip install -e '.[test]'``) before running them. .ci/run also installs the built wheel
into a fresh virtual environment without extras and runs ``handeye`` from there.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

import handeye_cli
from handeye_cli.capture.robot import import_rtde_receive
from handeye_cli.core.errors import MissingExtraError, UsageError

DISTRIBUTION = "handeye-cli"
PACKAGE = Path(handeye_cli.__file__).resolve().parent
#: the distribution that provides each third-party module the package imports at run time
RUNTIME_MODULES = {"cv2": "opencv-contrib-python-headless", "numpy": "numpy", "click": "click", "yaml": "pyyaml"}
#: modules of optional dependencies, and the extra that installs each
OPTIONAL_MODULES = {"rtde_receive": "ur", "rtde_control": "ur", "rosbags": "ros"}
MISSING_UR = "error: handeye capture needs the ur extra (the ur_rtde robot client): pip install 'handeye-cli[ur]'"


def _requirements() -> list[Requirement]:
    return [Requirement(line) for line in metadata.requires(DISTRIBUTION) or []]


def _extras_pulling(name: str, python_version: str) -> set[str | None]:
    """The extras (None: a plain install) under which ``name`` is installed on ``python_version``."""
    extras: list[str | None] = [None, *metadata.metadata(DISTRIBUTION).get_all("Provides-Extra", [])]
    pulled = set()
    for requirement in _requirements():
        if canonicalize_name(requirement.name) != canonicalize_name(name):
            continue
        for extra in extras:
            environment = {"extra": extra or "", "python_version": python_version}
            if requirement.marker is None or requirement.marker.evaluate(environment):
                pulled.add(extra)
    return pulled


def _type_checking_only(tree: ast.Module) -> set[int]:
    """The ids of the nodes under ``if TYPE_CHECKING:``: read by type checkers, never run."""
    inside = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
            inside.update(id(n) for branch in node.body for n in ast.walk(branch))
    return inside


def _third_party_imports() -> set[str]:
    """Top-level names of every non-standard-library module the package imports at run time, lazy
    imports included (not those under ``if TYPE_CHECKING:``, e.g. typing_extensions for core/records.py)."""
    found = set()
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text())
        typing_only = _type_checking_only(tree)
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.Import):
                found.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return found - set(sys.stdlib_module_names) - {"handeye_cli"}


def test_runtime_dependencies_are_what_the_package_imports():
    imported = _third_party_imports()
    undeclared = imported - set(RUNTIME_MODULES) - set(OPTIONAL_MODULES)
    assert not undeclared, f"the package imports {sorted(undeclared)}: declare them in pyproject.toml"
    plain = {canonicalize_name(r.name) for r in _requirements() if None in _extras_pulling(r.name, "3.11")}
    assert plain == {canonicalize_name(d) for d in RUNTIME_MODULES.values()}, (
        f"a plain install pulls {sorted(plain)} (stale metadata? reinstall: pip install -e '.[test]')")


# ur_rtde 1.6.5 has wheels for CPython 3.10-3.12: the test extra wants it there, never as a source build
@pytest.mark.parametrize(("python_version", "extras"),
                         [("3.10", {"ur", "all", "test"}), ("3.12", {"ur", "all", "test"}), ("3.13", {"ur", "all"})])
def test_ur_rtde_is_an_extra_and_scipy_is_for_the_tests(python_version, extras):
    assert _extras_pulling("ur-rtde", python_version) == extras
    assert _extras_pulling("scipy", python_version) == {"test"}
    assert {"ur", "all", "test"} <= set(metadata.metadata(DISTRIBUTION).get_all("Provides-Extra", []))


def test_version_is_single_sourced():
    assert handeye_cli.__version__ == metadata.version(DISTRIBUTION)


def test_metadata_names_the_python_versions_tested():
    meta = metadata.metadata(DISTRIBUTION)
    assert meta["Requires-Python"] == ">=3.10"
    classifiers = set(meta.get_all("Classifier", []))
    assert {f"Programming Language :: Python :: 3.{minor}" for minor in range(10, 14)} <= classifiers


# ------------------------------------------------------------------ without the ur extra

#: run first in the subprocess: a meta-path finder that refuses ur_rtde's modules, as if absent
REFUSE_UR_RTDE = textwrap.dedent("""
    import sys

    class RefuseUrRtde:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("rtde_receive", "rtde_control", "rtde_io"):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
            return None

    sys.meta_path.insert(0, RefuseUrRtde())
    for name in [m for m in sys.modules if m.split(".")[0] in ("rtde_receive", "rtde_control", "rtde_io")]:
        del sys.modules[name]
""")


def _handeye_without_ur_rtde(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    code = REFUSE_UR_RTDE + f"sys.argv = ['handeye', *{args!r}]\nfrom handeye_cli.app.cli import run\nrun()\n"
    env = {k: v for k, v in os.environ.items() if k != "HANDEYE_DEBUG"}
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120,
                          env=env, stdin=subprocess.DEVNULL)


def test_capture_without_the_ur_extra_says_which_extra_to_install(tmp_path):
    """``rtde_receive`` made unimportable in a subprocess simulates an install without the ur extra.

    (The real case, a fresh virtual environment with the wheel and no extras, is checked by
    .ci/run.) The error comes first, before the board, the camera or the robot are looked at:
    no board.yaml in the current folder, camera 0 and a robot address nothing listens on.
    """
    out = tmp_path / "session"
    proc = _handeye_without_ur_rtde(["capture", "--robot", "127.0.0.1", "--camera", "0", "--out", str(out)],
                                    tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [MISSING_UR]
    assert proc.stdout == ""
    assert not out.exists()


def test_capture_help_works_without_the_ur_extra(tmp_path):
    """As above, ``rtde_receive`` is refused in the subprocess: ``--help`` does not need it."""
    proc = _handeye_without_ur_rtde(["capture", "--help"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "--robot HOST" in proc.stdout


def test_a_broken_ur_rtde_says_to_reinstall_the_extra(monkeypatch):
    """An installed but unloadable ur_rtde (say a source build against another Boost)."""

    class BrokenUrRtde:
        def find_spec(self, name, path=None, target=None):
            if name == "rtde_receive":
                raise ImportError("libboost_thread.so.1.74.0: cannot open shared object file")
            return None

    monkeypatch.delitem(sys.modules, "rtde_receive", raising=False)
    monkeypatch.setattr(sys, "meta_path", [BrokenUrRtde(), *sys.meta_path])
    with pytest.raises(MissingExtraError) as caught:
        import_rtde_receive()
    assert isinstance(caught.value, UsageError) and caught.value.exit_code == 2
    assert str(caught.value) == (
        "handeye capture needs the ur extra (the ur_rtde robot client), which is installed but cannot be imported "
        "(libboost_thread.so.1.74.0: cannot open shared object file): reinstall it: "
        "pip install --force-reinstall 'handeye-cli[ur]'"
    )
