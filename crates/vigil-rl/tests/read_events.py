"""Reads a vigil run directory with the real external readers, for crates/vigil-rl/tests/logger.rs.

    python3 read_events.py DIR        TensorBoard scalars as JSON {tag: [[step, value], ...]}
    python3 read_events.py --csv DIR  progress.csv rows (header first) as JSON [[cell, ...], ...]

Scalars come from TensorBoard's own EventAccumulator (the loader behind `tensorboard --logdir`),
which checks every record's CRC; rows from Python's csv module.
"""

import csv
import json
import os
import sys


def scalars(run_dir):
    from tensorboard.backend.event_processing import event_accumulator

    # size_guidance 0 = keep every scalar: the default reservoir samples down to 10,000 per tag.
    acc = event_accumulator.EventAccumulator(run_dir, size_guidance={event_accumulator.SCALARS: 0})
    acc.Reload()
    return {tag: [[e.step, e.value] for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def rows(run_dir):
    with open(os.path.join(run_dir, "progress.csv"), newline="") as f:
        return list(csv.reader(f))


def main(args):
    if args[:1] == ["--csv"] and len(args) == 2:
        print(json.dumps(rows(args[1])))
    elif len(args) == 1 and not args[0].startswith("-"):
        print(json.dumps(scalars(args[0])))
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
