"""``python -m vigil.ray_grid``: a ``vigil reproduce`` grid as Ray tasks, then its report.

Each of ``--shards`` Ray tasks runs slice K/N of the grid (``vigil reproduce --shard K/N
--resume``) into ``<out>/shard-K`` — ``<out>`` must be storage every node of the cluster sees —
and when all are done the slices are merged into ``<out>/merged`` (``vigil reproduce
--merge``; the report is ``<out>/merged/report``), exactly as the Slurm job array does. A task that fails or whose node is lost is
retried by Ray and continues its slice (finished runs are skipped, killed ones resumed).

    python -m vigil.ray_grid --address auto --preset paper --shards 16 --out /shared/grid
    python -m vigil.ray_grid --preset tiny --shards 2 --out grid   # a local Ray

Without ``--address`` a local Ray is started (on 127.0.0.1 only) and stopped at the end.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path


def _vigil_command(*args: str) -> list[str]:
    """vigil's command line through this interpreter's package (``python -m vigil``: the binary
    the wheel ships, ``VIGIL_BIN`` or ``vigil`` on PATH, on every node)."""
    return [sys.executable, "-m", "vigil", *args]


def run_slice(preset: str, out: str, k: int, n: int, jobs: int) -> dict:
    """Runs slice ``k`` of ``n`` into ``out/shard-k``; returns its exit status and log tail."""
    command = _vigil_command("reproduce", "--preset", preset, "--shard", f"{k}/{n}",
                             "--out", os.path.join(out, f"shard-{k}"), "--jobs", str(jobs),
                             "--resume")
    done = subprocess.run(command, capture_output=True, text=True)
    return {"shard": k, "returncode": done.returncode, "stderr": done.stderr[-4000:],
            "host": os.uname().nodename}


def start_local(num_cpus: int) -> None:
    """Starts a local Ray whose every server listens on 127.0.0.1 only. Ray 2.x takes its
    node address from the route to the internet and binds its servers to every interface
    (``_node_ip_address="127.0.0.1"`` is replaced by the routable address); with
    ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` — despite its name, the switch of that code path
    on Linux too — the node is 127.0.0.1 and its gRPC servers bind to loopback. Usage
    statistics stay off. ``ray.shutdown()`` stops every process it started."""
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # for Ray's own processes
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray
    from ray._private import ray_constants

    ray_constants.ENABLE_RAY_CLUSTER = False  # read at call time; the import may be older
    ray.init(num_cpus=num_cpus, include_dashboard=False, configure_logging=False,
             log_to_driver=False)
    node = ray.util.get_node_ip_address()
    if node != "127.0.0.1":
        ray.shutdown()
        raise RuntimeError(f"the local Ray took the node address {node}, not 127.0.0.1")


def run_grid(preset: str, out: str | os.PathLike, shards: int, address: str | None = None,
             jobs: int = 1, retries: int = 2) -> Path:
    """Runs the grid of ``preset`` as ``shards`` Ray tasks of ``jobs`` CPUs each on the
    cluster at ``address`` (None: a local Ray on 127.0.0.1, stopped at the end), merges the
    slices and returns the report directory. Raises ``RuntimeError`` naming the slices that
    failed (their stderr included)."""
    import ray

    if shards < 1:
        raise ValueError(f"shards = {shards}: at least 1")
    out = os.path.abspath(os.fspath(out))
    os.makedirs(out, exist_ok=True)
    local = address is None
    if local:
        start_local(max(jobs, min(shards * jobs, os.cpu_count() or 1)))
    else:
        ray.init(address=address, configure_logging=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=jobs, max_retries=retries)(run_slice)
        results = ray.get([task.remote(preset, out, k, shards, jobs)
                           for k in range(1, shards + 1)])
    finally:
        if local:
            ray.shutdown()
    failed = [r for r in results if r["returncode"] != 0]
    if failed:
        detail = "\n".join(f"slice {r['shard']} on {r['host']} (exit {r['returncode']}):\n"
                           f"{r['stderr']}" for r in failed)
        raise RuntimeError(f"{len(failed)} of {shards} slices failed\n{detail}")
    merged = os.path.join(out, "merged")
    merge = _vigil_command("reproduce", "--merge",
                           *[os.path.join(out, f"shard-{k}") for k in range(1, shards + 1)],
                           "--out", merged)
    subprocess.run(merge, check=True)
    return Path(merged) / "report"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vigil.ray_grid", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--address", help="Ray cluster address (default: a local Ray)")
    parser.add_argument("--preset", default="quick", help="tiny, quick or paper")
    parser.add_argument("--shards", type=int, default=8, help="Ray tasks (slices of the grid)")
    parser.add_argument("--jobs", type=int, default=1, help="CPUs (runs at once) per task")
    parser.add_argument("--out", default="reproduce-grid",
                        help="grid root on storage every node sees")
    args = parser.parse_args(argv)
    try:
        report = run_grid(args.preset, args.out, args.shards, args.address, args.jobs)
    except (RuntimeError, ValueError, subprocess.CalledProcessError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"report: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
