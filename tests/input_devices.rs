//! The input threads on a fake `/dev/input` and `/sys/class/input`: these
//! machines have no input devices, so a device node is a FIFO the test
//! writes kernel-format events into (`struct input_event`, as evdev
//! delivers them), and unplugging is closing and removing it. The same
//! threads read a real keypad in the systemd VM (vm/guest/systemd.sh,
//! through uinput).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use roomsense::input::evdev::{InputEvent, KeyChange};
use roomsense::input::options::DeviceSelector;
use roomsense::input::{Action, InputMsg, InputOptions, InputSpec, spawn_devices};
use tokio::sync::mpsc;

const ENTER: u16 = 28;
const VOLUME_UP: u16 = 115;
const PLAY_PAUSE: u16 = 164;

fn mkfifo(path: &Path) {
    let status = Command::new("mkfifo").arg(path).status().unwrap();
    assert!(status.success(), "mkfifo {}", path.display());
}

fn spec(dev: &Path, sys: &Path, devices: Vec<DeviceSelector>) -> InputSpec {
    let mut spec = InputOptions::default().validate().unwrap();
    spec.devices = devices;
    spec.dev_root = dev.to_owned();
    spec.sys_root = sys.to_owned();
    spec
}

/// The next message, or a failure after 10 s.
fn next(rx: &mut mpsc::Receiver<InputMsg>) -> InputMsg {
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        if let Ok(msg) = rx.try_recv() {
            return msg;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no input message within 10 s"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A key press and release `held` seconds apart, with the EV_SYN reports.
fn click(t: f64, code: u16, held: f64) -> Vec<u8> {
    [
        InputEvent::key(t, code, KeyChange::Pressed),
        InputEvent::syn(t),
        InputEvent::key(t + held, code, KeyChange::Released),
        InputEvent::syn(t + held),
    ]
    .iter()
    .flat_map(InputEvent::encode)
    .collect()
}

fn action(msg: InputMsg) -> (Action, bool) {
    match msg {
        InputMsg::Press { press, .. } => (press.action, press.long),
        other => panic!("expected a press, got {other:?}"),
    }
}

/// Plug a "device" in: make the node and open its writing end (the reader
/// thread's open() completes once it is).
fn plug(node: &Path) -> std::fs::File {
    mkfifo(node);
    OpenOptions::new().write(true).open(node).unwrap()
}

#[test]
fn presses_long_presses_and_a_keypad_unplugged_and_plugged_again() {
    let dir = tempfile::tempdir().unwrap();
    let dev = dir.path().join("input");
    std::fs::create_dir(&dev).unwrap();
    let node = dev.join("keypad");
    let spec = spec(&dev, dir.path(), vec![DeviceSelector::Path(node.clone())]);
    let (tx, mut rx) = mpsc::channel(16);
    spawn_devices(&spec, &move |m| tx.blocking_send(m).is_ok()).unwrap();

    // Configured but not plugged in: said once.
    match next(&mut rx) {
        InputMsg::Unavailable {
            was_open, cause, ..
        } => {
            assert!(!was_open);
            assert!(cause.contains("keypad"), "{cause}");
        }
        other => panic!("{other:?}"),
    }
    let mut keypad = plug(&node);
    assert!(matches!(
        next(&mut rx),
        InputMsg::Opened { again: false, .. }
    ));
    keypad.write_all(&click(100.0, VOLUME_UP, 0.1)).unwrap();
    assert_eq!(action(next(&mut rx)), (Action::Louder, false));
    // A short and a long press of the key that has both.
    keypad.write_all(&click(101.0, ENTER, 0.15)).unwrap();
    assert_eq!(action(next(&mut rx)), (Action::Where, false));
    keypad.write_all(&click(102.0, ENTER, 1.2)).unwrap();
    assert_eq!(action(next(&mut rx)), (Action::Status, true));
    // Half an event now, the rest later: nothing is lost or garbled.
    let bytes = click(103.0, PLAY_PAUSE, 0.1);
    keypad.write_all(&bytes[..30]).unwrap();
    keypad.flush().unwrap();
    std::thread::sleep(Duration::from_millis(50));
    keypad.write_all(&bytes[30..]).unwrap();
    assert_eq!(action(next(&mut rx)), (Action::PauseResume, false));

    // Unplugged, then plugged in again: reported, reopened, working.
    drop(keypad);
    match next(&mut rx) {
        InputMsg::Unavailable { was_open, .. } => assert!(was_open),
        other => panic!("{other:?}"),
    }
    std::fs::remove_file(&node).unwrap();
    let mut keypad = plug(&node);
    assert!(matches!(
        next(&mut rx),
        InputMsg::Opened { again: true, .. }
    ));
    keypad.write_all(&click(200.0, VOLUME_UP, 0.1)).unwrap();
    assert_eq!(action(next(&mut rx)), (Action::Louder, false));
}

/// A fake sysfs entry `eventN` named `name`, and its node.
fn kernel_device(sys: &Path, dev: &Path, event: &str, name: &str) -> PathBuf {
    let d = sys.join(event).join("device");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("name"), format!("{name}\n")).unwrap();
    dev.join(event)
}

#[test]
fn a_device_named_in_the_config_is_found_when_it_appears() {
    let dir = tempfile::tempdir().unwrap();
    let (dev, sys) = (dir.path().join("dev"), dir.path().join("sys"));
    std::fs::create_dir_all(&dev).unwrap();
    std::fs::create_dir_all(&sys).unwrap();
    // Another device is there already; the keypad is not.
    let other = kernel_device(&sys, &dev, "event0", "AT Translated Set 2 keyboard");
    mkfifo(&other);
    let spec = spec(&dev, &sys, vec![DeviceSelector::Name("gpio-keys".into())]);
    let (tx, mut rx) = mpsc::channel(16);
    spawn_devices(&spec, &move |m| tx.blocking_send(m).is_ok()).unwrap();
    match next(&mut rx) {
        InputMsg::Unavailable { cause, .. } => {
            assert!(
                cause.contains("no input device is named \"gpio-keys\""),
                "{cause}"
            );
            assert!(cause.contains("AT Translated Set 2 keyboard"), "{cause}");
        }
        other => panic!("{other:?}"),
    }
    // The kernel describes it, then the node appears (inotify wakes the thread).
    let node = kernel_device(&sys, &dev, "event3", "gpio-keys");
    let mut keys = plug(&node);
    match next(&mut rx) {
        InputMsg::Opened { node: opened, .. } => assert_eq!(opened, node),
        other => panic!("{other:?}"),
    }
    keys.write_all(&click(5.0, ENTER, 0.1)).unwrap();
    assert_eq!(action(next(&mut rx)), (Action::Where, false));
}

/// A recorded stream (a file of kernel events) replays the same presses as
/// the live device did, then ends like an unplugged one.
#[test]
fn a_recorded_event_stream_gives_its_presses() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("presses.evdev");
    // What a keypad sends: autorepeat while held, presses of unbound keys,
    // and EV_SYN reports between.
    let mut stream = Vec::new();
    stream.extend(click(10.0, VOLUME_UP, 0.08));
    stream.extend(click(11.0, 30, 0.08)); // KEY_A: unbound
    stream.extend(
        [
            InputEvent::key(12.0, ENTER, KeyChange::Pressed),
            InputEvent::key(12.25, ENTER, KeyChange::Repeated),
            InputEvent::key(12.5, ENTER, KeyChange::Repeated),
            InputEvent::key(12.85, ENTER, KeyChange::Repeated),
            InputEvent::key(13.0, ENTER, KeyChange::Released),
        ]
        .iter()
        .flat_map(InputEvent::encode),
    );
    stream.extend(click(14.0, 114, 0.08));
    std::fs::write(&file, &stream).unwrap();
    let spec = spec(dir.path(), dir.path(), vec![DeviceSelector::Path(file)]);
    let (tx, mut rx) = mpsc::channel(16);
    spawn_devices(&spec, &move |m| tx.blocking_send(m).is_ok()).unwrap();
    assert!(matches!(next(&mut rx), InputMsg::Opened { .. }));
    assert_eq!(action(next(&mut rx)), (Action::Louder, false));
    // The long press acts once, on the autorepeat past 800 ms.
    assert_eq!(action(next(&mut rx)), (Action::Status, true));
    assert_eq!(action(next(&mut rx)), (Action::Quieter, false));
    assert!(matches!(
        next(&mut rx),
        InputMsg::Unavailable { was_open: true, .. }
    ));
}
