"""``python -m vigil``: the launcher executes the ``vigil`` binary, with its output and status."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from vigil import __main__ as launcher

REPO = Path(__file__).resolve().parents[3]
BINARY = os.environ.get("VIGIL_BIN", str(REPO / "target" / "release" / "vigil"))


def run(args, env=None):
    return subprocess.run(args, capture_output=True, text=True, env=env)


@pytest.mark.parametrize("args", [["--version"], ["estimate", "--model", "missing.onnx",
                                                  "--property", "p.toml", "--samples", "0"],
                                  ["no-such-command"]])
def test_python_m_vigil_is_the_binary(args):
    """Same stdout, stderr and exit status as the binary itself (VIGIL_BIN)."""
    ours = run([sys.executable, "-m", "vigil", *args])
    theirs = run([BINARY, *args])
    assert (ours.returncode, ours.stdout, ours.stderr) == \
        (theirs.returncode, theirs.stdout, theirs.stderr)


def without_vigil_bin(path):
    env = {k: v for k, v in os.environ.items() if k != "VIGIL_BIN"}
    env["PATH"] = str(path)
    return env


def test_the_shipped_binary_runs_without_vigil_bin_or_path(tmp_path):
    if not os.access(launcher.shipped(), os.X_OK):
        pytest.skip("this wheel was built without vigil/bin/vigil (scripts/test-python ships it)")
    out = run([sys.executable, "-m", "vigil", "--version"], env=without_vigil_bin(tmp_path))
    assert out.returncode == 0 and out.stdout.startswith("vigil "), out.stderr


def test_vigil_python_is_this_interpreter(tmp_path):
    """The binary's children (Safe-DroneRun) get VIGIL_PYTHON = this interpreter."""
    probe = tmp_path / "vigil"
    probe.write_text(f"#!/bin/sh\necho \"$VIGIL_PYTHON\" \"$0\" \"$@\"\nexit 3\n")
    probe.chmod(0o755)
    env = dict(os.environ, VIGIL_BIN=str(probe))
    env.pop("VIGIL_PYTHON", None)
    out = run([sys.executable, "-m", "vigil", "a b", "c"], env=env)
    assert out.returncode == 3
    assert out.stdout == f"{sys.executable} {probe} a b c\n"


def fake(directory, text):
    directory.mkdir()
    path = directory / "vigil"
    path.write_text(text)
    path.chmod(0o755)
    return path


def test_path_lookup_skips_launchers(tmp_path, monkeypatch):
    launcher_script = fake(tmp_path / "venv-bin", "#!/usr/bin/python3\n"
                           "from vigil.__main__ import main\nmain()\n")
    binary = fake(tmp_path / "cargo-bin", "#!/bin/sh\n")
    monkeypatch.delenv("VIGIL_BIN", raising=False)
    monkeypatch.setattr(launcher, "shipped", lambda: str(tmp_path / "none"))
    monkeypatch.setenv("PATH", os.pathsep.join([str(launcher_script.parent),
                                                str(binary.parent)]))
    assert launcher.find_binary() == str(binary)
    monkeypatch.setenv("PATH", str(launcher_script.parent))
    with pytest.raises(launcher.NoBinary, match="cargo install --path crates/vigil"):
        launcher.find_binary()


def test_without_a_binary_it_says_how_to_get_one(tmp_path):
    env = without_vigil_bin(tmp_path)
    code = ("import vigil.__main__ as m; m.shipped = lambda: '/nonexistent/vigil'; m.main()")
    out = run([sys.executable, "-c", code], env=env)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.startswith("error: no vigil binary") and "VIGIL_BIN" in out.stderr


def test_a_bad_vigil_bin_is_an_error_not_a_fallback(tmp_path):
    env = dict(os.environ, VIGIL_BIN=str(tmp_path / "missing"))
    out = run([sys.executable, "-m", "vigil", "--version"], env=env)
    assert out.returncode == 2 and "is not an executable file" in out.stderr
