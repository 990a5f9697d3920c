"""Checks what the systemd VM's journal and loopback recording hold
(vm/systemd-test runs this on the host after the guest's own checks).

    check-systemd.py SHARE

SHARE holds roomsense-journal.json (`journalctl -o json -u roomsense`),
rec.raw (the ALSA loopback's capture side: S16_LE, 22050 Hz, mono),
rec.start (the guest's clock when the recording started), times and
presses (vm/feeder/uinput-keys: "pressed CODE SECONDS" per key press).

1. Log priorities reach journald: the daemon's warnings ("no places are
   enrolled", "camera lost") are filed at priority 4, and no message still
   carries a "<N>" prefix (journald took it off every line).
2. Every announcement the journal says was spoken is in the recording
   where the journal puts it (its "spoken" line is written once playback
   ended, audio_ms after it started), about as long as espeak-ng rendered
   it; and the recording holds no speech that no announcement accounts for.
3. Each key press of the virtual keypad is answered with speech: the time
   from the press to the start of the next speech in the recording is the
   wearer's latency (printed; at most PRESS_LATENCY_MAX).
"""

import importlib.util
import json
import os
import re
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
spec = importlib.util.spec_from_file_location("check_drivers", os.path.join(HERE, "check-drivers.py"))
drivers = importlib.util.module_from_spec(spec)
spec.loader.exec_module(drivers)

# How far (s) a stretch of speech may sit from where the journal puts the
# announcement: the "spoken" line is written when the daemon task handles
# the speech thread's report (after snd_pcm_drain; under TCG that returns
# up to a buffer early with EIO, or late), and arecord starts a little
# after the guest read its clock.
PLACE_SLACK = 1.5
# A stretch lasts what espeak-ng rendered, give or take these seconds: the
# drivers test's slack, with more room above, since here the position is
# checked too and the host runs other VMs beside (gaps of up to 0.5 s
# were measured inside a 2 s sentence).
LENGTH_SLACK = (drivers.LENGTH_SLACK[0], 1.0)
# A press unanswered this long (s) is a failure: under TCG synthesis alone
# takes a second or more, and a long press acts on release.
PRESS_LATENCY_MAX = 10.0


def event(message):
    """The event a log line reports, without its level and fields:
    " WARN camera lost cause=..." -> "camera lost". A field may quote the
    same words (the status line's place="camera lost; waiting for it", at
    info), and is not that event."""
    text = re.sub(r"^\s*(ERROR|WARN|INFO|DEBUG|TRACE)\s+", "", str(message))
    return re.split(r"\s\w+=", text, maxsplit=1)[0].strip()


def fail(msg):
    print(f"check-systemd: FAILED: {msg}", file=sys.stderr)
    sys.exit(1)


def field(message, name):
    m = re.search(rf'\b{name}=("([^"]*)"|(\S+))', message)
    if not m:
        return None
    return m.group(2) if m.group(2) is not None else m.group(3)


def main():
    share = sys.argv[1]
    entries = [json.loads(line) for line in open(os.path.join(share, "roomsense-journal.json")) if line.startswith("{")]
    # The daemon's own lines (systemd's about the unit have another _PID / SYSLOG_IDENTIFIER).
    daemon = [e for e in entries if e.get("SYSLOG_IDENTIFIER") == "roomsense"]
    if not daemon:
        fail("the journal holds no line of the daemon")
    print(f"check-systemd: {len(daemon)} journal lines of the daemon")

    # 1. Priorities.
    prefixed = [e["MESSAGE"] for e in daemon if isinstance(e.get("MESSAGE"), str) and re.match(r"<\d>", e["MESSAGE"])]
    if prefixed:
        fail(f"journald kept the priority prefix of {len(prefixed)} lines, e.g. {prefixed[0]!r}")
    for needle in ("no places are enrolled", "camera lost"):
        found = [e for e in daemon if event(e.get("MESSAGE", "")).startswith(needle)]
        if not found:
            fail(f"no journal line says {needle!r}")
        prios = sorted({e.get("PRIORITY") for e in found})
        if prios != ["4"]:
            fail(f"{needle!r} is filed at priority {prios}, not 4 (warning)")
        print(f"check-systemd: {needle!r}: {len(found)} lines at priority 4 (warning)")
    by_prio = {}
    for e in daemon:
        by_prio[e.get("PRIORITY")] = by_prio.get(e.get("PRIORITY"), 0) + 1
    print(f"check-systemd: the daemon's lines by priority: {dict(sorted(by_prio.items()))}")

    # 2. The recording against the journal.
    rec_start = float(open(os.path.join(share, "rec.start")).read())
    rec = np.fromfile(os.path.join(share, "rec.raw"), dtype="<i2").astype(np.float64)
    print(f"check-systemd: recording {len(rec) / drivers.RATE:.1f} s")
    heard = drivers.bursts(drivers.envelope(rec))
    spoken = []
    for e in daemon:
        msg = str(e.get("MESSAGE", ""))
        if " spoken " not in f" {msg} ":
            continue
        end = int(e["__REALTIME_TIMESTAMP"]) / 1e6 - rec_start
        audio = int(field(msg, "audio_ms")) / 1000
        spoken.append({
            # Last on the line, unquoted (Display).
            "text": msg.split("text=", 1)[-1],
            "delivery": field(msg, "delivery"),
            "start": end - audio,
            "end": end,
            "audio": audio,
        })
    if not spoken:
        fail("the journal says nothing was spoken")
    # Each announcement to the stretch of speech that overlaps most where
    # the journal puts it, else the nearest. Two announcements in a row
    # ("You are in ..." then "Camera back" a quarter second after it, or a
    # key's "Louder" half a second after) are one stretch: the pause between
    # them is shorter than the pauses between words that bursts() bridges.
    # Nearest start alone gave the second of such a pair to the next
    # stretch when that one began closer to it.
    groups = {}
    for s in spoken:
        near = [i for i, (t0, t1) in enumerate(heard) if t0 < s["end"] + PLACE_SLACK and t1 > s["start"] - PLACE_SLACK]
        where = f"{s['start']:.1f}-{s['end']:.1f} s"
        if not near:
            fail(f"{s['text']!r} ({s['delivery']}) spoken at {where} by the journal: no speech in the recording there "
                 f"(speech at {[f'{a:.1f}-{b:.1f}' for a, b in heard]})")

        def overlap(i):
            return max(0.0, min(heard[i][1], s["end"]) - max(heard[i][0], s["start"]))

        i = min(near, key=lambda i: (-overlap(i), abs(heard[i][0] - s["start"])))
        groups.setdefault(i, []).append(s)
        print(f"check-systemd: {s['text']!r} ({s['delivery']}): journal {where}, "
              f"in the recording's {heard[i][0]:.1f}-{heard[i][1]:.1f} s")
    for i, group in sorted(groups.items()):
        t0, t1 = heard[i]
        got, want, n = t1 - t0, sum(s["audio"] for s in group), len(group)
        texts = [s["text"] for s in group]
        print(f"check-systemd: {t0:.1f}-{t1:.1f} s: {got:.2f} s of speech; {texts} rendered {want:.2f} s")
        # Per sentence the slack above, and between sentences at most the
        # pause that bursts() bridges.
        low, high = LENGTH_SLACK[0] * n, LENGTH_SLACK[1] * n + drivers.MAX_PAUSE * (n - 1)
        if not low <= got - want <= high:
            fail(f"the speech at {t0:.1f} s lasts {got:.2f} s; {texts} take {want:.2f} s")
    stray = [heard[i] for i in range(len(heard)) if i not in groups]
    if stray:
        fail(f"speech in the recording that no announcement accounts for: {[f'{a:.1f}-{b:.1f} s' for a, b in stray]}")
    unplayed = [s["text"] for s in spoken if s["delivery"] != "played"]
    if unplayed:
        fail(f"heard in the recording but ALSA reported these as not played: {unplayed}")

    # 3. Key press to speech, on the guest's one clock: the press (uinput-keys),
    # the daemon's "button" line for it, and the start of the playback that
    # answers it (its "spoken" line's time less audio_ms; the answer waits for
    # a sentence already playing).
    presses = []
    path = os.path.join(share, "presses")
    if os.path.exists(path):
        for line in open(path):
            parts = line.split()
            if len(parts) == 3 and parts[0] == "pressed":
                presses.append((int(parts[1]), float(parts[2])))
    buttons = [int(e["__REALTIME_TIMESTAMP"]) / 1e6 for e in daemon
               if str(e.get("MESSAGE", "")).split(" device=")[0].strip().endswith("button")]
    if not presses:
        fail("no key press of the virtual keypad is recorded (presses)")
    if len(buttons) != len(presses):
        fail(f"{len(presses)} key presses but {len(buttons)} 'button' lines in the journal")
    to_daemon, to_speech = [], []
    for (code, at), heard_at in zip(presses, buttons):
        answer = [s for s in spoken if s["end"] + rec_start > heard_at]
        if not answer or answer[0]["start"] + rec_start - at > PRESS_LATENCY_MAX:
            fail(f"key {code} pressed: nothing spoken within {PRESS_LATENCY_MAX} s")
        start = max(answer[0]["start"] + rec_start, heard_at)
        to_daemon.append(heard_at - at)
        to_speech.append(start - at)
        print(f"check-systemd: key {code}: in the daemon after {heard_at - at:.3f} s, "
              f"{answer[0]['text']!r} playing after {start - at:.2f} s")
    for name, values in (("key press to the daemon", to_daemon), ("key press to speech", to_speech)):
        values.sort()
        print(f"check-systemd: {name} under TCG: median {values[len(values) // 2]:.3f} s, "
              f"max {values[-1]:.3f} s over {len(values)} presses")

    times = dict(line.strip().split("=", 1) for line in open(os.path.join(share, "times")) if "=" in line)
    print("check-systemd: times: " + ", ".join(f"{k} {v} s" for k, v in times.items()))
    print("check-systemd: ok")


if __name__ == "__main__":
    main()
