# Runs inside the systemd VM (bash, as root, from the 9p share at $S, as
# vmtest.service once the system is up): installs the roomsense package
# with dpkg and checks the unit under systemd, in the order a helper (and
# then the wearer, with a keypad) meets it. Each check says "ok:" or "FAILED:"; a failure does not stop the
# checks after it. The exit status is the number of failures. Times go to
# $S/times (name=seconds) for the host; the host also checks the speech in
# the loopback recording against the journal (vm/check-systemd.py).
set -u
S=/mnt/share
FAILS=0
FRAMES=$(ls $S/frames | wc -l)
VIVID="n_devs=1 node_types=0x101 num_inputs=1 input_types=0x3 num_outputs=1 output_types=0x1"
CONFIG=/etc/roomsense/roomsense.toml
SITE=/var/lib/roomsense/site

say() { echo "guest: $(cut -d' ' -f1 /proc/uptime) $*"; }
ok() { say "ok: $*"; }
bad() {
    say "FAILED: $*"
    FAILS=$((FAILS + 1))
}
check() { # check DESCRIPTION COMMAND...
    local what=$1
    shift
    if "$@"; then ok "$what"; else bad "$what"; fi
}
now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }
record_time() {
    echo "$1=$2" >>$S/times
    say "time $1: $2 s"
}

# Waits up to $2 seconds for the command $1 to succeed, trying every half
# second (by the clock: under TCG one journalctl takes a second or more).
wait_for() {
    local deadline=$((SECONDS + $2))
    until eval "$1"; do
        [ $SECONDS -lt $deadline ] || return 1
        sleep 0.5
    done
}

prop() { systemctl show -p "$1" --value roomsense.service; }
# The daemon's journal since $since_cursor (messages only).
journal() { journalctl -u roomsense.service -o cat --no-pager "$@" 2>/dev/null; }
count() { journal | grep -c -- "$1"; }
spoken() { journal | grep ' spoken ' | grep -c -- "$1"; }
# Whether nothing plays on the loopback: the daemon opens the playback
# device for each sentence and closes it once the sentence is out.
silent() {
    local f
    for f in /proc/asound/Loopback/pcm0p/sub*/status; do
        [ -e "$f" ] || return 1
        [ "$(cat "$f")" = closed ] || return 1
    done
}
# SIGSTOPs process $1 between two sentences, trying for up to $2 seconds: a
# sentence begun before the stop is let go on (SIGCONT) and tried again.
stop_between_sentences() {
    local deadline=$((SECONDS + $2))
    while [ $SECONDS -lt $deadline ]; do
        if silent; then
            kill -STOP "$1"
            silent && return 0
            kill -CONT "$1"
        fi
        sleep 0.5
    done
    return 1
}

configure_vivid() {
    # 1280x720p24 on both nodes, YUYV, the output looped into the capture
    # without on-screen text (as vm/guest/drivers.sh).
    idx=$(v4l2-ctl -d /dev/video1 --list-dv-timings | awk '
        /Index:/ { i = $2 } /Active width: 1280/ { w = 1 } /Active height: 720/ { if (w) h = 1 }
        /24.00 frames per second/ { if (h) { print i; exit } } /^$/ { w = 0; h = 0 }')
    [ -n "$idx" ] || return 1
    v4l2-ctl -d /dev/video1 --set-dv-bt-timings index="$idx" &&
        v4l2-ctl -d /dev/video0 --set-dv-bt-timings index="$idx" &&
        v4l2-ctl -d /dev/video1 --set-fmt-video-out width=1280,height=720,pixelformat=YUYV &&
        v4l2-ctl -d /dev/video0 --set-fmt-video width=1280,height=720,pixelformat=YUYV &&
        v4l2-ctl -d /dev/video0 -c loop_video=1,osd_text_mode=2
}

# Shows frames $1..$2 on vivid's output node; each SIGUSR1 moves on one.
feeder=
feed() {
    stop_feed
    : >$S/fed.txt
    vivid-feed /dev/video1 $S/frames "$1" "$2" >>$S/fed.txt 2>>$S/feeder.log &
    feeder=$!
    wait_for "[ -s $S/fed.txt ]" 10 || bad "vivid-feed did not start (feeder.log)"
}
stop_feed() {
    [ -n "$feeder" ] || return 0
    kill "$feeder" 2>/dev/null
    wait "$feeder" 2>/dev/null
    feeder=
}
# One walk frame further each time the daemon has recognised a frame (its
# per-frame trace line, in the journal through the drop-in below): the
# emulated CPU takes seconds a frame. Runs until killed.
stepper= follower=
step_walk() {
    rm -f /run/vm-steps
    mkfifo /run/vm-steps
    journalctl -u roomsense.service -f -n 0 -o cat >/run/vm-steps 2>/dev/null &
    follower=$!
    while read -r line; do
        case $line in *" recognised "*) kill -USR1 "$feeder" 2>/dev/null ;; esac
    done </run/vm-steps &
    stepper=$!
}
stop_stepping() {
    [ -n "$stepper" ] || return 0
    kill "$follower" "$stepper" 2>/dev/null
    wait "$follower" "$stepper" 2>/dev/null
    stepper= follower=
}

say "systemd $(systemctl --version | head -n 1 | cut -d' ' -f2) is PID 1: $(cat /proc/1/comm)"

# --- The drivers, as on a board: udev names the nodes' groups -----------
modprobe snd-aloop
modprobe vivid $VIVID
udevadm settle
wait_for '[ -c /dev/video0 ] && [ -c /dev/video1 ] && [ -c /dev/snd/pcmC0D0p ]' 10 || bad "no vivid or snd-aloop nodes"
check "vivid configured: 1280x720p24 YUYV, looped" configure_vivid
check "udev gave /dev/video0 to group video and /dev/snd/pcmC0D0p to audio ($(stat -c '%G %a' /dev/video0), $(stat -c '%G %a' /dev/snd/pcmC0D0p))" \
    test "$(stat -c %G /dev/video0)" = video -a "$(stat -c %G /dev/snd/pcmC0D0p)" = audio

# What roomsense plays to the loopback is recorded from its other end
# (S16_LE 22050 Hz mono, what espeak-ng renders); the host finds speech in
# it where the journal says an announcement was played.
nice -n -10 arecord -q -B 2000000 -D hw:Loopback,1,0 -f S16_LE -r 22050 -c 1 -t raw $S/rec.raw &
recorder=$!
now >$S/rec.start

# Test instrumentation, not the unit: the recognizer's per-frame trace line
# lets the walk step in time with recognition.
mkdir -p /etc/systemd/system/roomsense.service.d
printf '[Service]\nEnvironment=RUST_LOG=info,roomsense::daemon::recognizer=trace\n' \
    >/etc/systemd/system/roomsense.service.d/vm-trace.conf

# --- 1. Installed with no site: says so once and waits ----------------------
t=$(now)
dpkg -i $S/roomsense.deb >$S/dpkg.log 2>&1 || bad "dpkg -i failed (dpkg.log)"
record_time install_and_start "$(since "$t")"
check "the unit is enabled" test "$(systemctl is-enabled roomsense.service)" = enabled
check "postinst started it: active (running)" test "$(prop ActiveState)/$(prop SubState)" = active/running
check "Type=notify, WatchdogSec=10s" test "$(prop Type) $(prop WatchdogUSec)" = "notify 10s"
pid=$(prop MainPID)
uid=$(awk '/^Uid:/ { print $2 }' /proc/"$pid"/status)
groups=$(awk '/^Groups:/ { $1 = ""; print }' /proc/"$pid"/status)
video=$(getent group video | cut -d: -f3)
audio=$(getent group audio | cut -d: -f3)
input=$(getent group input | cut -d: -f3)
has_group() { case " $groups " in *" $1 "*) true ;; *) false ;; esac; }
check "runs as the package's user roomsense (uid $uid: $(getent passwd "$uid" | cut -d: -f1)) with groups video ($video), audio ($audio) and input ($input): $groups" \
    eval '[ "$(getent passwd "$uid" | cut -d: -f1)" = roomsense ] && has_group "$video" && has_group "$audio" && has_group "$input"'
wait_for "[ \$(spoken 'No places are enrolled') -ge 1 ]" 60 || bad "'No places are enrolled' was not spoken"
# Longer than 5 restarts of RestartSec=2s would take, and than two site retries.
sleep 15
check "no site: still active after 15 s, no restart (NRestarts=$(prop NRestarts))" \
    test "$(prop ActiveState)/$(prop NRestarts)/$(prop MainPID)" = "active/0/$pid"
check "no site: 'No places are enrolled' spoken once ($(spoken 'No places are enrolled'))" \
    test "$(spoken 'No places are enrolled')" = 1
check "no site: the warning is in journalctl -p warning" \
    eval "journal -p warning | grep -q 'no places are enrolled'"

# --- 2. The helper points the config at this camera, enrols, reloads -----
# Test instrumentation: under TCG (on a host shared with other builds) one
# frame takes 3-20 s, and the unit's WatchdogSec=10s (2 ping periods per
# frame) killed the daemon mid-walk; the emulated CPU gets 30 s. Checked
# above: the package's unit says 10 s.
printf '[Service]\nWatchdogSec=30s\n' >/etc/systemd/system/roomsense.service.d/vm-watchdog.conf
systemctl daemon-reload
sed -i -e 's/^width = .*/width = 1280/' -e 's/^height = .*/height = 720/' -e 's/^fps = .*/fps = 24/' \
    -e 's|^audio_device = .*|audio_device = "hw:Loopback,0"|' \
    -e 's|^devices = \[\]|devices = ["roomsense-test-keypad"]|' $CONFIG
cp $CONFIG $S/roomsense.toml
roomsense check-config $CONFIG >/dev/null || bad "the edited config does not check"
systemctl restart roomsense.service || bad "restart after the config change failed"
feed 0 $((FRAMES - 1))
# The site trained elsewhere arrives whole (a folder renamed into place), as
# the README tells a helper; then the reload.
running=$(count 'roomsense running')
cp -r $S/site /var/lib/roomsense/.site.new && mv /var/lib/roomsense/.site.new $SITE
systemctl reload roomsense.service || bad "systemctl reload failed"
wait_for "[ \$(count 'roomsense running') -gt $running ]" 120 || bad "no 'roomsense running' after the enrolment and reload"
check "after enrolment + reload the camera opens in the sandbox" eval "journal | grep -q 'camera opened'"
wait_for "[ \$(count ' recognised ') -ge 2 ]" 120 && ok "after enrolment + reload frames are recognised" ||
    bad "no frame recognised after the enrolment and reload"

# --- 3. systemctl start: READY=1 and the first room spoken ----------------
systemctl stop roomsense.service
feed 0 $((FRAMES - 1))
spoken_before=$(journal | grep -c ' spoken ')
step_walk
t=$(now)
systemctl start roomsense.service || bad "systemctl start failed"
ready=$(since "$t")
record_time start_to_ready "$ready"
check "systemctl start returned with the unit active (running)" test "$(prop ActiveState)/$(prop SubState)" = active/running
restarts=$(prop NRestarts)
first_room() { journal | grep ' spoken ' | tail -n +$((spoken_before + 1)) | grep -cE 'kind="?(place|floor|area)'; }
if wait_for "[ \$(first_room) -ge 1 ]" 300; then
    # The journal's own time stamp of the "spoken" line (after playback).
    at=$(journalctl -u roomsense.service -o short-unix --no-pager | grep ' spoken ' |
        tail -n +$((spoken_before + 1)) | grep -E 'kind="?(place|floor|area)' | head -n 1 | cut -d' ' -f1)
    record_time start_to_first_room "$(awk -v a="$t" -v b="$at" 'BEGIN { printf "%.1f", b - a }')"
    got=$(journal | grep ' spoken ' | tail -n +$((spoken_before + 1)) | grep -E 'kind="?(place|floor|area)' | head -n 1 | sed 's/.*text=//')
    check "first room spoken: '$got' (the file-based replay of the route: '$(cat $S/first-room.txt)')" \
        test "$got" = "$(cat $S/first-room.txt)"
else
    bad "no room spoken within 300 s of the start ($(count ' recognised ') frames recognised)"
fi
stop_stepping
check "no restart during the walk (NRestarts $restarts -> $(prop NRestarts))" test "$(prop NRestarts)" = "$restarts"

# --- 4. Enrol one more place with the CLI, reload --------------------------
places() { roomsense landmarks list --site $SITE 2>/dev/null | head -n 1 | sed -n 's/.* \([0-9]*\) places,.*/\1/p'; }
before=$(places)
t=$(now)
roomsense --log warn enroll --site $SITE --labels $S/extra/extra.csv --label place >$S/enroll.log 2>&1 ||
    bad "roomsense enroll failed (enroll.log)"
record_time enroll_3_frames "$(since "$t")"
after=$(places)
check "enroll added a place ($before -> $after places)" test "$after" = $((before + 1))
reloaded=$(count 'site reloaded')
systemctl reload roomsense.service || bad "systemctl reload failed"
if wait_for "[ \$(count 'site reloaded') -gt $reloaded ]" 300; then
    ok "reload: $(journal | grep 'site reloaded' | tail -n 1)"
    check "the reloaded site has the new place" eval "journal | grep 'site reloaded' | tail -n 1 | grep -q 'places=$after '"
else
    bad "no 'site reloaded' in the journal after the enrolment ($(journal | grep -i reload | tail -n 2 | tr '\n' ' '))"
fi
check "still active after the reload, no restart (NRestarts $restarts -> $(prop NRestarts))" \
    test "$(prop ActiveState)/$(prop NRestarts)" = "active/$restarts"

# --- 5. The wearer's buttons: a keypad plugged in, pressed, unplugged -----
# uinput-keys makes a virtual keypad (an evdev device, as a USB keypad or a
# board's gpio-keys is); the config names it since step 2, so the daemon
# has been waiting for it.
modprobe evdev
modprobe uinput
keypad=
start_keypad() {
    rm -f /run/keys.in
    mkfifo /run/keys.in
    uinput-keys roomsense-test-keypad </run/keys.in >>$S/presses 2>>$S/keypad.log &
    keypad=$!
    exec 7>/run/keys.in
}
stop_keypad() {
    exec 7>&-
    wait "$keypad" 2>/dev/null
    keypad=
}
press() { echo "$1 ${2:-60}" >&7; }
# Presses KEY $1 (held $3 ms) and waits for its answer $2 to be spoken.
press_and_hear() {
    local before
    before=$(spoken "$2")
    press "$1" "${3:-60}"
    if wait_for "[ \$(spoken '$2') -gt $before ]" 60; then
        ok "key $1 (${3:-60} ms): '$2' spoken"
    else
        bad "key $1: '$2' was not spoken within 60 s ($(journal | grep -E ' button | spoken ' | tail -n 2 | tr '\n' ' '))"
    fi
}
check "the configured keypad is missing: said in the journal" eval "journal -p warning | grep -q 'input device missing'"
start_keypad
wait_for "[ \$(count 'input device open') -ge 1 ]" 30 && ok "plugged in: $(journal | grep 'input device open' | tail -n 1)" ||
    bad "the daemon did not open the keypad within 30 s ($(cat $S/keypad.log))"
press_and_hear 115 Louder
press_and_hear 115 Louder
check "the volume is kept for the next start: $(tr '\n' ' ' </var/lib/private/roomsense/wearer.toml)" \
    grep -q '^volume = 140' /var/lib/private/roomsense/wearer.toml
press_and_hear 163 Faster
press_and_hear 165 Slower
press_and_hear 164 'Announcements paused'
press_and_hear 164 'Announcements on'
# Where (a short press of Enter) and the status (a long one): what they say
# depends on the walk, so their kind of utterance is checked.
kind_said() { journal | grep ' spoken ' | grep -cE "kind=\"?$1\"? "; }
press_for_kind() {
    local before
    before=$(kind_said "$2")
    press 28 "$1"
    if wait_for "[ \$(kind_said '$2') -gt $before ]" 60; then
        ok "Enter held $1 ms: $(journal | grep ' spoken ' | grep -E "kind=\"?$2" | tail -n 1 | sed 's/.*text=//')"
    else
        bad "Enter held $1 ms spoke no $2 ($(journal | grep -E ' button | spoken ' | tail -n 2 | tr '\n' ' '))"
    fi
}
press_for_kind 60 '(repeat|floor|area|unsure)'
press_for_kind 1200 status
# Backspace: the last announcement again (not "Louder" and the like).
before=$(kind_said repeat)
press 14
wait_for "[ \$(kind_said repeat) -gt $before ]" 60 &&
    ok "Backspace repeated: $(journal | grep ' spoken ' | grep -E 'kind="?repeat' | tail -n 1 | sed 's/.*text=//')" ||
    bad "Backspace repeated nothing"
stop_keypad
wait_for "[ \$(count 'input device lost') -ge 1 ]" 30 && ok "unplugged: $(journal | grep 'input device lost' | tail -n 1)" ||
    bad "the daemon did not notice the keypad going away"
start_keypad
wait_for "[ \$(count 'input device back') -ge 1 ]" 30 && ok "plugged in again: $(journal | grep 'input device back' | tail -n 1)" ||
    bad "the daemon did not reopen the keypad within 30 s"
press_and_hear 114 Quieter
stop_keypad

# The control socket is the roomsense group's: a helper program in it may ask.
useradd -M -N -G roomsense helper && useradd -M -N stranger
check "a user in group roomsense asks: $(runuser -u helper -- roomsense ask status 2>&1)" \
    eval "runuser -u helper -- roomsense ask status | grep -q '\"places\"'"
check "a user outside it is refused: $(runuser -u stranger -- roomsense ask status 2>&1)" \
    eval "! runuser -u stranger -- roomsense ask status 2>&1 | grep -q '\"places\"'"

# --- 6. The camera goes away: a warning in the journal ---------------------
v4l2-ctl -d /dev/video0 -c disconnect=1 >/dev/null 2>&1
stop_feed
if wait_for "journal -p warning | grep -q 'camera lost'" 60; then
    ok "journalctl -u roomsense -p warning: $(journal -p warning | grep 'camera lost' | head -n 1)"
else
    bad "no 'camera lost' in journalctl -p warning (the daemon logged: $(journal | grep -i 'camera' | tail -n 2 | tr '\n' ' '))"
fi
# The wearer hears it ("Camera back" may replace it in the queue when the
# camera returns before it was said).
camera_said() { journal | grep ' spoken ' | grep -cE 'text=Camera (lost|back)'; }
if wait_for "[ \$(camera_said) -ge 1 ]" 60; then
    ok "the wearer heard it: $(journal | grep ' spoken ' | grep -E 'text=Camera (lost|back)' | sed 's/.*text=//' | tr '\n' ',')"
else
    bad "neither 'Camera lost' nor 'Camera back' was spoken within 60 s of the warning"
fi
journal -p warning >$S/warnings.txt
feed 0 0
# SIGSTOP in the middle of a sentence (after "Camera back" the room is said
# again) cuts it before its "spoken" line is written, and the recording would
# hold speech that no line accounts for: stop the daemon between sentences.

# --- 7. A hung daemon: SIGSTOP, the watchdog kills, systemd restarts ------
pid=$(prop MainPID)
restarts=$(prop NRestarts)
stop_between_sentences "$pid" 60 || bad "the daemon never fell silent within 60 s to be stopped"
t=$(now)
if wait_for "[ \"\$(prop NRestarts)\" -gt $restarts ] && [ \"\$(prop SubState)\" = running ]" 180; then
    record_time sigstop_to_restarted "$(since "$t")"
    ok "the watchdog killed the stopped daemon and systemd restarted it (NRestarts $restarts -> $(prop NRestarts), pid $pid -> $(prop MainPID))"
    check "systemd says why: watchdog timeout" eval "journalctl -u roomsense.service -o cat --no-pager | grep -q 'Watchdog timeout'"
    wait_for "journal | grep \"the wearer's settings\" | grep -q 'volume=120'" 60 &&
        ok "the restarted daemon kept the wearer's volume: $(journal | grep "the wearer's settings" | tail -n 1)" ||
        bad "the restarted daemon did not read the wearer's volume 120 ($(journal | grep "wearer" | tail -n 2 | tr '\n' ' '))"
else
    bad "the stopped daemon was not restarted within 180 s (NRestarts $(prop NRestarts), $(prop ActiveState)/$(prop SubState), result $(prop Result))"
fi

stop_feed
systemctl stop roomsense.service
kill "$recorder" 2>/dev/null
wait "$recorder" 2>/dev/null
say "done: $FAILS failed"
exit $FAILS
