"""Checks what the drivers VM recorded (vm/drivers-test runs this on the host).

    check-drivers.py SHARE EXPECTED

SHARE holds the guest's events.jsonl (roomsense run --events), rec.raw (the
ALSA loopback's capture side: S16_LE, 22050 Hz, mono) and guest.log;
EXPECTED the places the file-based replay of the same walk announced.

1. The places announced through the real driver are the replay's, in order
   (a repeat after a camera loss is the daemon saying again where the wearer
   is, not a new answer; "not sure" is time-driven and not compared).
2. Each camera loss (vivid's disconnect control; rmmod + modprobe) is said
   "Camera lost" then "Camera back", and frames are recognised after the
   replug.
3. The recording holds one stretch of speech per announcement the events
   file says was spoken, in that order and nothing else, each about as long
   as espeak-ng's own rendering of the sentence (synthesised here); those
   ALSA reported as failed are listed.
"""

import json
import os
import subprocess
import sys
import tempfile
import wave

import numpy as np

RATE = 22050
# 5 ms envelope windows.
HOP = 110
# Level, not waveform: under TCG the loopback's timing jitters and arm64's
# espeak-ng renders other phases, so correlating waveforms or envelopes
# found sentences in the wrong places. A stretch of speech is louder than
# SPEECH_RMS (espeak-ng at volume 100 peaks near 10 000; the idle loopback
# records exact zeros), with pauses under MAX_PAUSE between words.
SPEECH_RMS = 200.0
MAX_PAUSE = 0.5
# Each stretch lasts what espeak-ng's own rendering of the sentence lasts,
# give or take these seconds: the loopback may lose a stream's last tens of
# ms, and under TCG it adds 0.1-0.4 s of gaps inside the speech (measured;
# its timer falls behind, and drain then times out with EIO). The shortest
# sentences ("Camera back", 0.69 s) and the longest ("I am not sure where
# you are", 1.44 s) stay told apart.
LENGTH_SLACK = (-0.3, 0.5)


def fail(msg):
    print(f"check-drivers: FAILED: {msg}", file=sys.stderr)
    sys.exit(1)


def collapse(places):
    out = []
    for p in places:
        if not out or out[-1] != p:
            out.append(p)
    return out


def synthesise(text, voice, rate, volume, pitch):
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "ref.wav")
        subprocess.run(
            ["espeak-ng", "-v", voice, "-s", str(rate), "-a", str(volume), "-p", str(pitch), "-w", path, text],
            check=True,
        )
        with wave.open(path) as w:
            assert w.getframerate() == RATE and w.getnchannels() == 1 and w.getsampwidth() == 2
            return np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(np.float64)


def envelope(samples):
    """RMS per HOP samples: espeak-ng on another CPU (arm64) renders the same
    phonemes with other phases, so waveforms need not correlate; envelopes do."""
    n = len(samples) // HOP
    return np.sqrt(np.mean(samples[: n * HOP].reshape(n, HOP) ** 2, axis=1))


def bursts(env):
    """(start, end) seconds of each stretch louder than SPEECH_RMS, gaps
    shorter than MAX_PAUSE (between words) bridged."""
    loud = env > SPEECH_RMS
    out = []
    i = 0
    while i < len(loud):
        if loud[i]:
            j = i
            while j < len(loud) and loud[j]:
                j += 1
            t0, t1 = i * HOP / RATE, j * HOP / RATE
            if out and t0 - out[-1][1] < MAX_PAUSE:
                out[-1] = (out[-1][0], t1)
            else:
                out.append((t0, t1))
            i = j
        else:
            i += 1
    return out


def best_match(rec, ref):
    """(offset, normalised correlation) of ref's best match inside rec."""
    n = len(rec) + len(ref)
    size = 1 << (n - 1).bit_length()
    corr = np.fft.irfft(np.fft.rfft(rec, size) * np.conj(np.fft.rfft(ref, size)), size)[: len(rec) - len(ref) + 1]
    csum = np.concatenate(([0.0], np.cumsum(rec * rec)))
    window = csum[len(ref) :] - csum[: len(rec) - len(ref) + 1]
    norm = np.sqrt(np.maximum(window, 1e-9)) * np.sqrt(np.sum(ref * ref))
    score = corr / norm
    # Silence scores nothing, whatever the arithmetic says.
    score[window < 1e-3 * np.sum(ref * ref)] = 0.0
    i = int(np.argmax(score))
    return i, float(score[i])


def main():
    share, expected_path = sys.argv[1], sys.argv[2]
    events = [json.loads(line) for line in open(os.path.join(share, "events.jsonl"))]
    expected = [line.strip() for line in open(expected_path) if line.strip()]
    utterances = [e for e in events if e["type"] == "utterance"]
    camera_texts = {"Camera lost", "Camera back"}
    # "I am not sure" (place null) is said after unsure_after_seconds without
    # certainty: emulated recognition takes seconds a frame, so the walk is
    # several times slower than the replay's 1 frame/s and may earn one.
    # Any place or group named must be the replay's.
    places = [u["place"] for u in utterances if u["text"] not in camera_texts and u["place"] is not None]
    said = [u["text"] for u in utterances]
    print(f"check-drivers: said {said}")

    # 1. The file-based replay's answers: never a place or group it did not
    # name, in its order, and at least one of them. Not every one of them,
    # nor necessarily its last: the walk steps a frame per recognition, and a
    # recognition that started before the step sees the frame before again
    # (a repeat: no observation, see src/recognizer/recognize.rs), so the
    # belief moves at other times than the replay's; and after each camera
    # loss the belief starts afresh, which the replay never does. (Seen: the
    # certain answer after the first loss alternated between the central
    # area and one central place, each for less than stable_seconds, so the
    # walk ended before either was said.) The exact list on exact frames is
    # tests/replay_golden.rs's.
    said_places, replay_places = collapse(places), collapse(expected)
    rest = iter(replay_places)
    in_order = all(any(p == q for q in rest) for p in said_places)
    if not said_places or not in_order:
        fail(f"announced places {places}, the file-based replay announced {expected}")
    if said_places != replay_places:
        print(f"check-drivers: {len(said_places)} of the replay's {len(replay_places)} announcements said (the rest not sure)")

    # 2. Two losses, each said once each way, in order; recognition resumes.
    camera = [u["text"] for u in utterances if u["text"] in camera_texts]
    if camera != ["Camera lost", "Camera back"] * 2:
        fail(f"camera announcements {camera}, expected lost/back twice")
    status = [e["status"] for e in events if e["type"] == "capture" and e["status"] in ("lost", "back")]
    if status != ["lost", "back"] * 2:
        fail(f"capture events {status}, expected lost/back twice")
    last_back = max(i for i, e in enumerate(events) if e["type"] == "capture" and e["status"] == "back")
    resumed = [e for e in events[last_back:] if e["type"] == "recognition" and e["place"] is not None]
    if not resumed:
        fail("no frame was recognised after the replug")
    print(f"check-drivers: {len(resumed)} frames recognised after the replug")

    # 3. The loopback recording holds what was spoken, in order, and nothing else.
    spoken = [e for e in events if e["type"] == "speech" and e["outcome"] == "spoken"]
    if not spoken:
        fail(f"nothing was spoken: {events_speech(events)}")
    if len(spoken) != len(said):
        # The speech stage replaces an announcement still queued by a newer
        # one ("Camera lost" by "Camera back" after a short loss) and writes
        # no speech line for it: listed, not failed.
        print(f"check-drivers: {len(said)} announcements decided, {len(spoken)} spoken: {events_speech(events)}")
    unplayed = [e["text"] for e in spoken if e.get("delivery") != "played"]
    if unplayed:
        # ALSA said the playback failed (the daemon logged "no audio
        # output"): the recording shows whether the wearer heard it anyway.
        print(f"check-drivers: ALSA reported these as not played: {unplayed}")
    rec = np.fromfile(os.path.join(share, "rec.raw"), dtype="<i2").astype(np.float64)
    print(f"check-drivers: recording {len(rec) / RATE:.1f} s")
    heard = bursts(envelope(rec))
    cfg = speech_settings(os.path.join(share, "roomsense.toml"))
    print(f"check-drivers: speech in the recording at {[f'{t0:.1f}-{t1:.1f} s' for t0, t1 in heard]}")
    # Announcements played back to back ("Camera lost", "Camera back" after
    # a short loss) make one stretch: it must then last as long as both.
    lengths = []
    for e in spoken:
        ref = bursts(envelope(synthesise(e["text"], *cfg)))
        lengths.append(ref[-1][1] - ref[0][0])
    i = 0
    for t0, t1 in heard:
        if i == len(spoken):
            fail(f"speech at {t0:.1f}-{t1:.1f} s that no announcement accounts for")
        got = t1 - t0
        group, want = [spoken[i]["text"]], lengths[i]
        i += 1
        while got - want > LENGTH_SLACK[1] * len(group) and i < len(spoken):
            group.append(spoken[i]["text"])
            want += lengths[i]
            i += 1
        print(f"check-drivers: {group} at {t0:.1f} s: {got:.2f} s of speech, espeak-ng alone {want:.2f} s")
        if not LENGTH_SLACK[0] * len(group) <= got - want <= LENGTH_SLACK[1] * len(group):
            fail(f"the speech at {t0:.1f} s lasts {got:.2f} s; {group} take {want:.2f} s")
    if i != len(spoken):
        fail(f"no speech in the recording for {[e['text'] for e in spoken[i:]]}")
    print("check-drivers: ok")


def events_speech(events):
    return [(e["text"], e["outcome"], e.get("delivery"), e.get("error")) for e in events if e["type"] == "speech"]


def speech_settings(config):
    """voice, rate, volume, pitch of the [speech] section."""
    import tomllib

    with open(config, "rb") as f:
        s = tomllib.load(f)["speech"]
    # An unset voice is the language's own (src/speech/language.rs).
    voice = s.get("voice", s.get("language", "en"))
    return voice, s["rate"], s["volume"], s["pitch"]


if __name__ == "__main__":
    main()
