# Runs inside the drivers VM (busybox sh, as root, from the 9p share at
# $S): loads vivid and snd-aloop, loops frames of a real walk from vivid's
# HDMI output node into its capture node while `roomsense run` captures
# from it and speaks to the ALSA loopback, which is recorded. Then unplugs
# the camera twice (vivid's `disconnect` control; rmmod + modprobe).
# The host (vm/drivers-test) checks what was said and recorded.
set -eu
S=/mnt/share
FRAMES=$(ls /walk | wc -l)
# vivid as the issue describes it: one HDMI capture input, one HDMI output.
VIVID="n_devs=1 node_types=0x101 num_inputs=1 input_types=0x3 num_outputs=1 output_types=0x1"
# The walk: f14_hallway_left (frames 0-27), then f22_central_main (28-47).
# The camera is unplugged between the two clips and again at the end.
PART_A_END=27
WALK_END=$((FRAMES - 1))
REPLUG_FROM=$((FRAMES - 8))

say() { echo "guest: $(cut -d' ' -f1 /proc/uptime) $*"; }
fail() {
    say "FAILED: $*"
    exit 1
}

# Waits up to $2 tenths of a second for the command $1 to succeed.
wait_for() {
    _tries=0
    until eval "$1"; do
        _tries=$((_tries + 1))
        [ $_tries -lt "$2" ] || return 1
        sleep 0.1
    done
}

setup_vivid() {
    modprobe vivid $VIVID
    wait_for '[ -c /dev/video0 ] && [ -c /dev/video1 ]' 50 || fail "vivid made no /dev/video0 and /dev/video1"
    configure_vivid
}

configure_vivid() {
    # The index of 1280x720p24 in vivid's timings list (the same on both
    # nodes): a CTA-861 timing vivid knows, 16:9 like the walk's frames, and
    # the slowest 720p one (the loop copies every frame).
    idx=$(v4l2-ctl -d /dev/video1 --list-dv-timings | awk '
        /Index:/ { i = $2 } /Active width: 1280/ { w = 1 } /Active height: 720/ { if (w) h = 1 }
        /24.00 frames per second/ { if (h) { print i; exit } } /^$/ { w = 0; h = 0 }')
    [ -n "$idx" ] || fail "vivid lists no 1280x720p24 timing"
    v4l2-ctl -d /dev/video1 --set-dv-bt-timings index="$idx"
    v4l2-ctl -d /dev/video0 --set-dv-bt-timings index="$idx"
    v4l2-ctl -d /dev/video1 --set-fmt-video-out width=1280,height=720,pixelformat=YUYV
    v4l2-ctl -d /dev/video0 --set-fmt-video width=1280,height=720,pixelformat=YUYV
    # What is written to the output comes out of the capture node unchanged:
    # no on-screen text (osd_text_mode 2 = none).
    v4l2-ctl -d /dev/video0 -c loop_video=1,osd_text_mode=2
}

# roomsense opens the camera by a stable name, as udev's /dev/v4l/by-id/
# links are on a board: made once vivid is configured (roomsense would
# otherwise grab a fresh node at its default timing before S_FMT), removed
# before it is unloaded.
CAMERA=/dev/v4l/by-id/vivid-camera
plug() { mkdir -p /dev/v4l/by-id && ln -sfn /dev/video0 $CAMERA; }
unplug() { rm -f $CAMERA; }

# Shows frames $1..$2 on the output node (vm/feeder/vivid-feed), one more
# for each `step`; its output (the frame shown) goes to fed.txt.
feed() {
    lines=$(cat $S/fed.txt 2>/dev/null | wc -l)
    vivid-feed /dev/video1 /walk "$1" "$2" >>$S/fed.txt 2>>$S/feeder.log &
    feeder=$!
    # Its first line says it streams (and handles SIGUSR1, which would
    # otherwise kill it): a line of an earlier feeder does not count.
    wait_for "[ \$(wc -l <$S/fed.txt) -gt $lines ]" 100 || fail "vivid-feed did not start (feeder.log)"
}

stop_feed() {
    kill "$feeder" 2>/dev/null || true
    wait "$feeder" 2>/dev/null || true
}

# Frames roomsense has recognised so far (its per-frame trace line; the
# events file is buffered, the log is not).
recognised() { grep -c ' recognised' $S/roomsense.log || true; }
said() { grep -c "$1" $S/roomsense.log || true; }

# Steps the walk to frame $1, one frame per frame roomsense recognised (the
# emulated CPU recognises a frame in seconds: held frames stand for the
# camera's many near-identical ones), then lets $2 more be recognised.
walk_to() {
    n=$(recognised)
    while :; do
        shown=$(tail -n 1 $S/fed.txt)
        [ "$shown" -lt "$1" ] || break
        wait_for "[ \$(recognised) -gt $n ]" 600 || fail "roomsense recognised no frame for 60 s (at walk frame $shown)"
        n=$(recognised)
        kill -USR1 "$feeder"
        wait_for "[ \"\$(tail -n 1 $S/fed.txt)\" != $shown ]" 100 || fail "vivid-feed did not move on from frame $shown"
    done
    wait_for "[ \$(recognised) -ge $((n + $2)) ]" 600 || fail "roomsense stopped recognising at walk frame $1"
}

modprobe snd-aloop
setup_vivid
plug
# The site on the guest's own file system (the daemon locks it with flock).
cp -r $S/site /tmp/site
say "vivid and snd-aloop loaded"

# The loop is bit-exact: capture a frame while the first one is shown.
feed 0 0
v4l2-ctl -d /dev/video0 --stream-mmap --stream-skip=4 --stream-count=1 --stream-to=/tmp/looped.yuyv
cmp /tmp/looped.yuyv /walk/00000.yuyv && say "loop: bit-exact" || { cp /tmp/looped.yuyv $S/; fail "the captured frame differs from the one written (kept as looped.yuyv)"; }
stop_feed

# The wearer's walk, recorded from the loopback's other end.
arecord -q -D hw:Loopback,1 -f S16_LE -r 22050 -c 1 -t raw $S/rec.raw &
recorder=$!
feed 0 $WALK_END
say "roomsense starts"
# The log exists before the walk counts its lines (the daemon's shell
# opens it only once it runs: on a loaded host, after the first count).
: >$S/roomsense.log
roomsense --log info,roomsense::daemon::recognizer=trace run --config $S/roomsense.toml --events $S/events.jsonl 2>$S/roomsense.log &
daemon=$!
walk_to $PART_A_END 3
say "walked to frame $PART_A_END, $(recognised) frames recognised"

say "disconnect"
v4l2-ctl -d /dev/video0 -c disconnect=1 || true
stop_feed
wait_for "[ \$(said 'camera lost') -ge 1 ]" 300 || fail "roomsense did not notice the disconnect"
# vivid comes back once every handle is closed, with its timings and
# formats (roomsense may already be streaming again: no S_FMT now).
wait_for 'v4l2-ctl -d /dev/video1 --get-fmt-video-out >/dev/null 2>&1' 100 || fail "vivid did not reconnect"
feed $((PART_A_END + 1)) $WALK_END
wait_for "[ \$(said 'camera back') -ge 1 ]" 900 || fail "no 'camera back' after the disconnect"
say "camera back after the disconnect"
walk_to $WALK_END 3
say "walked to frame $WALK_END, $(recognised) frames recognised"

say "unplug: rmmod vivid"
stop_feed
unplug
v4l2-ctl -d /dev/video0 -c disconnect=1 || true
# roomsense lets go of the node once its dequeue fails; rmmod then works.
wait_for 'rmmod vivid 2>/dev/null' 100 || fail "rmmod vivid kept failing (still in use)"
wait_for "[ \$(said 'camera lost') -ge 2 ]" 300 || fail "roomsense did not notice the second loss"
say "vivid removed"
sleep 3
setup_vivid
plug
say "vivid loaded again"
feed $REPLUG_FROM $WALK_END
wait_for "[ \$(said 'camera back') -ge 2 ]" 1200 || fail "no 'camera back' after the replug"
say "camera back after the replug"
before=$(recognised)
walk_to $WALK_END 3
say "recognitions: $before at the replug, $(recognised) now"

kill -TERM $daemon
wait $daemon && say "roomsense stopped: exit 0" || say "roomsense stopped: exit $?"
stop_feed
kill $recorder 2>/dev/null || true
say "done"
