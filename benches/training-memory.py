#!/usr/bin/env python3
"""Peak memory and time of training a site and enrolling into it, as a
helper runs them, over the benchmark's frames and over 10 000 frames.

    benches/training-memory.py [ROOMSENSE_BINARY] [LABELS_CSV] [FRAMES ...]

For each frame count N (default: every row of the labels CSV, then 10000)
it writes a labels CSV of N rows (the benchmark's rows in order, repeated
until there are N: the frames are real, their count is what grows), then
runs `roomsense train-codebook` and `roomsense enroll --labels` on it with
the default descriptor and prints one line per command:

    train-codebook: <N> frames, <S> s, <M> MB peak (VmHWM)

Memory is the kernel's peak resident set of the process (/usr/bin/time's
"Maximum resident set size", the same VmHWM the commands print). A streamed
training holds the codebook's sample and at most 4096 frames' VLADs, so
its peak grows sub-linearly with N.
"""

import csv
import os
import subprocess
import sys
import tempfile

BIN = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else "target/release/roomsense")
LABELS = os.path.abspath(sys.argv[2] if len(sys.argv) > 2 else "../shared/data/ie-tower/labels.csv")
COUNTS = [int(n) for n in sys.argv[3:]]


def rows_of(path):
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        base = os.path.dirname(path)
        rows = [dict(r, path=os.path.join(base, r["path"])) for r in reader]
        return reader.fieldnames, rows


def write_csv(path, fields, rows, n):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for i in range(n):
            w.writerow(rows[i % len(rows)])


def timed(args):
    run = subprocess.run(["/usr/bin/time", "-f", "%e %M"] + args,
                         capture_output=True, text=True)
    if run.returncode != 0:
        sys.exit(f"{' '.join(args)} failed:\n{run.stderr[-2000:]}")
    seconds, kb = run.stderr.strip().splitlines()[-1].split()
    return float(seconds), int(kb) / 1024


def main():
    fields, rows = rows_of(LABELS)
    for n in COUNTS or [len(rows), 10000]:
        with tempfile.TemporaryDirectory() as tmp:
            labels = os.path.join(tmp, "labels.csv")
            write_csv(labels, fields, rows, n)
            site = os.path.join(tmp, "site")
            s, mb = timed([BIN, "train-codebook", "--labels", labels, "--out", site])
            print(f"train-codebook: {n} frames, {s:.0f} s, {mb:.0f} MB peak", flush=True)
            s, mb = timed([BIN, "enroll", "--site", site, "--labels", labels])
            print(f"enroll: {n} frames, {s:.0f} s, {mb:.0f} MB peak", flush=True)


if __name__ == "__main__":
    main()
