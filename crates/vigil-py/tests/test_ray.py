"""python -m vigil.ray_grid: the tiny grid as Ray tasks on a local Ray, merged."""

import json
import os
import subprocess
import sys

import pytest

ray = pytest.importorskip("ray")

from vigil import ray_grid  # noqa: E402


def tables_without_times(report):
    """tables.json with each table's measured times blanked (as the Rust tests compare)."""
    with open(os.path.join(report, "tables.json")) as f:
        tables = json.load(f)
    for t in tables:
        for row in t["rows"]:
            for c in t["time_columns"]:
                row[c] = None
    return tables


def test_the_tiny_grid_on_ray_equals_one_unsharded_run(tmp_path):
    report = ray_grid.run_grid("tiny", tmp_path / "grid", shards=2, jobs=1)
    assert (report / "index.html").exists() and (report / "tables.json").exists()
    for k in (1, 2):
        assert (tmp_path / "grid" / f"shard-{k}").is_dir()
    assert not ray.is_initialized()  # the local Ray was stopped
    whole = tmp_path / "whole"
    subprocess.run([sys.executable, "-m", "vigil", "reproduce", "--preset", "tiny", "--out",
                    str(whole)], check=True, capture_output=True)
    assert tables_without_times(report) == tables_without_times(whole / "report")


def listening():
    """The TCP sockets listening on this machine: (address, port) from /proc/net/tcp{,6}."""
    found = set()
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = open(name).read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            if state == "0A":  # LISTEN
                address, port = local.split(":")
                found.add((address, int(port, 16)))
    return found


LOOPBACK = {"0100007F", "00000000000000000000000001000000",
            "0000000000000000FFFF00000100007F"}


def test_the_local_ray_listens_on_loopback_only_and_stops():
    before = listening()
    ray_grid.start_local(1)
    try:
        opened = listening() - before
        assert opened, "Ray opened no listening socket?"
        assert {a for a, _ in opened} <= LOOPBACK, opened
    finally:
        ray.shutdown()
    assert not ray.is_initialized()


def test_a_failing_slice_is_reported_with_its_error(tmp_path):
    with pytest.raises(RuntimeError, match="slices failed"):
        ray_grid.run_grid("no-such-preset", tmp_path / "bad", shards=1, retries=0)
