"""``python -m vigil ...`` (and the ``vigil`` script): vigil's command line, the binary itself.

The package does not link the command line; this launcher executes the ``vigil`` binary in
its place (``os.execv`` on POSIX, so exit status, signals and stdio are the binary's). The
binary is, in this order: ``VIGIL_BIN`` if set; the one the wheel ships (``vigil/bin/vigil``,
present when the wheel was built with it, as ``scripts/test-python`` builds it); else a
``vigil`` on ``PATH`` that is not a launcher like this one. ``VIGIL_PYTHON`` is set to this
interpreter (unless already set) for the Python parts the command line runs
(``vigil reproduce``'s Safe-DroneRun).
"""

import os
import signal
import sys

#: The binary's file name on this system.
BINARY = "vigil.exe" if os.name == "nt" else "vigil"

#: What a ``vigil`` script of this package contains (pip writes ``from vigil.__main__ import
#: main``): such a file on PATH is a launcher, and executing it would come back here.
LAUNCHER_MARK = b"vigil.__main__"

HOW_TO_GET_IT = ("install the command line with `cargo install --path crates/vigil` (from a "
                 "checkout of vigil) or set VIGIL_BIN to the path of a vigil binary")


class NoBinary(Exception):
    """No usable ``vigil`` binary: the message says where it looked and how to get one."""


def _executable(path: str) -> bool:
    return os.path.isfile(path) and os.access(path, os.X_OK)


def _is_launcher(path: str) -> bool:
    """Whether ``path`` is this script, or another Python launcher of a vigil package."""
    try:
        if sys.argv and sys.argv[0] and os.path.samefile(path, sys.argv[0]):
            return True
    except OSError:  # argv[0] is no file (`python -c`)
        pass
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    return head.startswith(b"#!") and LAUNCHER_MARK in head


def shipped() -> str:
    """Where the wheel puts the binary (it may not be there: a wheel built without it)."""
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), "bin", BINARY)


def find_binary() -> str:
    """The ``vigil`` binary to run: ``VIGIL_BIN``, the shipped one, or one on ``PATH``."""
    configured = os.environ.get("VIGIL_BIN")
    if configured:
        if not _executable(configured):
            raise NoBinary(f"VIGIL_BIN={configured} is not an executable file; unset it or "
                           f"point it at a vigil binary")
        return configured
    if _executable(shipped()):
        return shipped()
    for directory in os.environ.get("PATH", "").split(os.pathsep):
        candidate = os.path.join(directory or os.curdir, BINARY)
        if _executable(candidate) and not _is_launcher(candidate):
            return candidate
    raise NoBinary(f"no vigil binary: VIGIL_BIN is not set, this package was built without one "
                   f"({shipped()} is missing) and PATH has none; {HOW_TO_GET_IT}")


def main() -> None:
    """Runs the command line on ``sys.argv`` and exits with its status."""
    try:
        binary = find_binary()
    except NoBinary as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    # What `vigil reproduce` runs Python parts (Safe-DroneRun) with: this interpreter.
    os.environ.setdefault("VIGIL_PYTHON", sys.executable)
    argv = ["vigil", *sys.argv[1:]]
    sys.stdout.flush()
    sys.stderr.flush()
    if os.name == "nt":  # no exec that keeps the console: a child, and its status
        import subprocess

        sys.exit(subprocess.call([binary, *argv[1:]]))
    # Python ignores SIGPIPE and SIGXFSZ, and an ignored signal stays ignored across exec:
    # the binary starts with the dispositions a shell gives it.
    for name in ("SIGPIPE", "SIGXFSZ"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_DFL)
    try:
        os.execv(binary, argv)
    except OSError as e:
        print(f"error: cannot run {binary}: {e.strerror}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
