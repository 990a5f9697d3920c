#!/usr/bin/env python3
"""Key press to the start of speech, measured on the real binary.

    benches/key-latency.py [ROOMSENSE_BINARY] [PRESSES]

Runs `roomsense run` as the service would (espeak-ng speaking to ALSA's
"null" device, no camera: the daemon says "No camera" and keeps answering)
with its [input] device a FIFO in a temporary folder, into which this script
writes key presses in the kernel's `struct input_event` layout, alternating
volume up and volume down. For each press it takes the time just before
the write and the time of the daemon's "speaking" log line (written right
before the audio goes to ALSA, after synthesis) and prints the median, p95
and max of the difference. The site is the demo's (`roomsense demo
--workdir`), made first.
"""

import os
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone

BIN = sys.argv[1] if len(sys.argv) > 1 else "target/release/roomsense"
PRESSES = int(sys.argv[2]) if len(sys.argv) > 2 else 20
KEY_VOLUMEUP, KEY_VOLUMEDOWN, EV_KEY, EV_SYN = 115, 114, 1, 0


def event(kind, code, value, t):
    sec = int(t)
    return struct.pack("qqHHi", sec, int((t - sec) * 1e6), kind, code, value)


def click(code):
    t = time.time()
    return b"".join([event(EV_KEY, code, 1, t), event(EV_SYN, 0, 0, t),
                     event(EV_KEY, code, 0, t + 0.05), event(EV_SYN, 0, 0, t + 0.05)])


def stamp(line):
    # tracing's terminal format: "2026-12-17T15:04:05.123456Z  DEBUG ..."
    return datetime.strptime(line.split()[0], "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=timezone.utc).timestamp()


def main():
    work = tempfile.mkdtemp(prefix="key-latency-")
    subprocess.run([BIN, "--log", "warn", "demo", "--workdir", work], check=True, stdout=subprocess.DEVNULL)
    dev = os.path.join(work, "input")
    os.mkdir(dev)
    fifo = os.path.join(dev, "keypad")
    os.mkfifo(fifo)
    config = os.path.join(work, "roomsense.toml")
    with open(config, "w") as f:
        f.write(f"""[site]
path = "{work}/site"
[capture]
device = "{work}/no-camera"
[speech]
audio_device = "null"
[daemon]
control_socket = ""
wearer_settings = ""
[input]
devices = ["{fifo}"]
""")
    log = open(os.path.join(work, "run.log"), "w+")
    daemon = subprocess.Popen([BIN, "--log", "info,roomsense::speech::sink=debug", "run", "--config", config],
                              stderr=log, stdout=subprocess.DEVNULL, env={**os.environ, "NO_COLOR": "1"})
    try:
        keypad = open(fifo, "wb", buffering=0)  # returns once the daemon opened it
        time.sleep(3)  # "Ready" and "No camera" said first
        pressed = []
        for i in range(PRESSES):
            code = KEY_VOLUMEUP if i % 2 == 0 else KEY_VOLUMEDOWN
            pressed.append(time.time())
            keypad.write(click(code))
            time.sleep(1.5)
    finally:
        daemon.terminate()
        daemon.wait()
    log.seek(0)
    spoken = [stamp(l) for l in log if " speaking " in l and ("Louder" in l or "Quieter" in l)]
    latencies = []
    for t in pressed:
        after = [s for s in spoken if s >= t]
        if after:
            latencies.append(after[0] - t)
    if len(latencies) != len(pressed):
        sys.exit(f"key-latency: {len(pressed)} presses but {len(latencies)} answers (log: {log.name})")
    latencies.sort()
    ms = [1000 * x for x in latencies]
    print(f"key press to speech: median {statistics.median(ms):.1f} ms, "
          f"p95 {ms[int(0.95 * (len(ms) - 1))]:.1f} ms, max {ms[-1]:.1f} ms over {len(ms)} presses "
          f"(espeak-ng synthesis included; {BIN})")


if __name__ == "__main__":
    main()
