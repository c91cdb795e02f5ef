"""``python -m vigil ...`` (and the ``vigil`` script): vigil's command line, as the binary."""

import os
import signal
import sys


def main() -> None:
    """Runs the command line on ``sys.argv`` and exits with its status."""
    from vigil import _vigil

    # Ctrl-C stops a command as it stops the binary (Python's handler would only set a flag
    # while the Rust command runs).
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    # What `vigil reproduce` runs Python parts (Safe-DroneRun) with: this interpreter.
    os.environ.setdefault("VIGIL_PYTHON", sys.executable)
    sys.exit(_vigil.main(["vigil", *sys.argv[1:]]))


if __name__ == "__main__":
    main()
