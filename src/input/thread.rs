//! One reading thread per configured input device ("input-N").
//!
//! The thread opens the device (a path, or the `eventN` whose kernel name
//! matches), blocks in read() until the kernel has events (no CPU while no
//! key is pressed), turns them into [`Press`]es with [`Presses`] and sends
//! them to the daemon. A device that is missing or goes away (a keypad
//! unplugged: read() fails with ENODEV) is reported once; the thread then
//! sleeps on an inotify watch of the device folder (`/dev/input`) and tries
//! again when a node appears or changes, so a keypad plugged in later works
//! within a fraction of a second. Where the folder cannot be watched it
//! retries every [`RETRY_WITHOUT_INOTIFY`].
//!
//! Messages go to a callback (the daemon's: a channel send) that answers
//! whether anyone still listens; the threads end when nobody does (at the
//! next event or retry). One blocked in read() stays until the process
//! exits, which costs nothing.

use std::fs::File;
use std::io::Read;
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::Duration;

use super::evdev::{EVENT_SIZE, EventDecoder};
use super::keymap::{Press, Presses};
use super::options::{DeviceSelector, InputSpec};

/// Without inotify (no device folder yet), look again this often.
pub const RETRY_WITHOUT_INOTIFY: Duration = Duration::from_secs(2);
/// After a change in the device folder, udev still creates the
/// `by-path`/`by-id` links and sets the node's group: wait this long first.
const SETTLE: Duration = Duration::from_millis(200);

/// What an input thread tells the daemon.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum InputMsg {
    Press {
        device: String,
        press: Press,
    },
    /// The device is open (`again`: after it was lost).
    Opened {
        device: String,
        node: PathBuf,
        again: bool,
    },
    /// The device cannot be opened (`was_open`: it was lost while in use).
    Unavailable {
        device: String,
        cause: String,
        was_open: bool,
    },
}

/// Where an input thread sends its messages; false once nobody listens.
/// Called on the input thread: it may block (a full queue).
pub trait InputSink: Fn(InputMsg) -> bool + Send + Clone + 'static {}
impl<F: Fn(InputMsg) -> bool + Send + Clone + 'static> InputSink for F {}

/// Start a thread per device of `spec`; their messages go to `send`.
pub fn spawn_devices(
    spec: &InputSpec,
    send: &impl InputSink,
) -> std::io::Result<Vec<JoinHandle<()>>> {
    spec.devices
        .iter()
        .enumerate()
        .map(|(i, selector)| {
            let (spec, selector, send) = (spec.clone(), selector.clone(), send.clone());
            std::thread::Builder::new()
                .name(format!("input-{i}"))
                .spawn(move || serve(&spec, &selector, &send))
        })
        .collect()
}

/// Why reading stopped.
enum Stopped {
    /// The device went away or failed; wait for it.
    Gone(String),
    /// The daemon is gone.
    Closed,
}

fn serve(spec: &InputSpec, selector: &DeviceSelector, send: &impl InputSink) {
    let device = selector.to_string();
    let mut presses = Presses::new(spec.map.clone());
    // Created before the first open so that a node appearing between a
    // failed open and the wait still wakes it.
    let watch = watch(&spec.dev_root);
    let mut was_open = false;
    let mut reported = false;
    loop {
        let stopped = match open(spec, selector) {
            Ok((file, node)) => {
                reported = false;
                let opened = InputMsg::Opened {
                    device: device.clone(),
                    node,
                    again: was_open,
                };
                if !send(opened) {
                    return;
                }
                was_open = true;
                let stopped = read_presses(file, &mut presses, &device, send);
                presses.forget();
                stopped
            }
            Err(cause) => Stopped::Gone(cause),
        };
        match stopped {
            Stopped::Closed => return,
            Stopped::Gone(cause) => {
                if !reported {
                    reported = true;
                    let msg = InputMsg::Unavailable {
                        device: device.clone(),
                        cause,
                        was_open,
                    };
                    if !send(msg) {
                        return;
                    }
                }
            }
        }
        wait_for_change(watch.as_ref());
    }
}

/// Open the device `selector` names; returns it and the node opened.
fn open(spec: &InputSpec, selector: &DeviceSelector) -> Result<(File, PathBuf), String> {
    let node = match selector {
        DeviceSelector::Path(p) => p.clone(),
        DeviceSelector::Name(name) => find_by_name(&spec.sys_root, &spec.dev_root, name)?,
    };
    let file = File::open(&node).map_err(|e| format!("cannot open {}: {e}", node.display()))?;
    Ok((file, node))
}

/// The `eventN` node whose kernel name (`<sys>/eventN/device/name`) is `name`.
fn find_by_name(sys_root: &Path, dev_root: &Path, name: &str) -> Result<PathBuf, String> {
    let entries = std::fs::read_dir(sys_root)
        .map_err(|e| format!("cannot list input devices in {}: {e}", sys_root.display()))?;
    let mut seen = Vec::new();
    let mut found: Vec<String> = entries
        .filter_map(Result::ok)
        .filter_map(|e| {
            let event = e.file_name().to_string_lossy().into_owned();
            if !event.starts_with("event") {
                return None;
            }
            let kernel_name = std::fs::read_to_string(e.path().join("device/name")).ok()?;
            let kernel_name = kernel_name.trim().to_owned();
            let matches = kernel_name == name;
            seen.push(kernel_name);
            matches.then_some(event)
        })
        .collect();
    // The lowest eventN when a device has several nodes of one name.
    found.sort_by_key(|e| e[5..].parse::<u32>().unwrap_or(u32::MAX));
    match found.first() {
        Some(event) => Ok(dev_root.join(event)),
        None => {
            seen.sort();
            seen.dedup();
            Err(format!(
                "no input device is named {name:?} (present: {})",
                if seen.is_empty() {
                    "none".to_owned()
                } else {
                    seen.join(", ")
                }
            ))
        }
    }
}

/// Read events until the device goes away or the daemon does.
fn read_presses(
    mut file: File,
    presses: &mut Presses,
    device: &str,
    send: &impl InputSink,
) -> Stopped {
    let mut decoder = EventDecoder::default();
    let mut buf = [0u8; 64 * EVENT_SIZE];
    loop {
        let n = match file.read(&mut buf) {
            Ok(0) => return Stopped::Gone("the device closed (end of stream)".into()),
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            // ENODEV: unplugged.
            Err(e) => return Stopped::Gone(format!("cannot read: {e}")),
        };
        for event in decoder.push(&buf[..n]) {
            if let Some(press) = presses.feed(&event) {
                let msg = InputMsg::Press {
                    device: device.to_owned(),
                    press,
                };
                if !send(msg) {
                    return Stopped::Closed;
                }
            }
        }
    }
}

/// An inotify watch on the device folder, if it can be had.
fn watch(dir: &Path) -> Option<OwnedFd> {
    use rustix::fs::inotify;
    let fd = inotify::init(inotify::CreateFlags::CLOEXEC).ok()?;
    let flags =
        inotify::WatchFlags::CREATE | inotify::WatchFlags::ATTRIB | inotify::WatchFlags::MOVED_TO;
    match inotify::add_watch(&fd, dir, flags) {
        Ok(_) => Some(fd),
        Err(e) => {
            tracing::debug!(dir = %dir.display(), cause = %e, "cannot watch for input devices; retrying every 2 s");
            None
        }
    }
}

/// Block until something changes in the watched folder (then let udev
/// settle), or sleep [`RETRY_WITHOUT_INOTIFY`] without a watch.
fn wait_for_change(watch: Option<&OwnedFd>) {
    let Some(fd) = watch else {
        std::thread::sleep(RETRY_WITHOUT_INOTIFY);
        return;
    };
    let mut buf = [std::mem::MaybeUninit::<u8>::uninit(); 4096];
    let mut reader = rustix::fs::inotify::Reader::new(fd, &mut buf);
    if reader.next().is_err() {
        std::thread::sleep(RETRY_WITHOUT_INOTIFY);
        return;
    }
    std::thread::sleep(SETTLE);
}
