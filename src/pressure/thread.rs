//! The pressure thread: a named `std::thread` ("pressure") that reads a
//! barometer a few times a second and hands the readings to the recognizer.
//!
//! # Hand-off
//! A bounded mailbox: at most [`MAX_QUEUED_SAMPLES`] unread samples, newest
//! wins (an unread old sample is dropped for a new one: the height now is
//! what matters). Status events ([`PressureEvent::Lost`],
//! [`PressureEvent::Back`]) are kept in order beside the samples, never
//! replaced by them, at most [`MAX_STATUS_EVENTS`].
//!
//! # Failures
//! A sensor that is missing or fails to read is reported once
//! ([`PressureEvent::Lost`], with the error naming the file), then reopened
//! through the [`PressureFactory`] with backoff (1 s doubling to 64 s, as the
//! camera: [`crate::capture::thread::Backoff`]); the first reading after it
//! sends [`PressureEvent::Back`]. The thread never gives up on its own: a
//! barometer is optional, the daemon goes on with vision alone meanwhile.
//!
//! # Clock
//! Sample times are seconds since the `origin` instant passed to
//! [`PressureThread::spawn`]; the daemon passes the instant the capture
//! thread started, so pressure and frames share one clock (within the time
//! the camera takes to open, well under a second; the filter settles
//! heights over seconds).
//!
//! Dropping the [`PressureThread`] stops and joins the thread; its sleeps
//! wake at once.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tracing::{info, warn};

use super::{PressureError, PressureSample};
use crate::capture::BackoffSpec;
use crate::capture::thread::Backoff;

/// Unread samples kept (newest wins).
pub const MAX_QUEUED_SAMPLES: usize = 16;
/// Unread status events kept (oldest go first).
pub const MAX_STATUS_EVENTS: usize = 16;

/// Something that reads pressure (an IIO device, a test script).
pub trait PressureSource: Send {
    /// One reading in hPa.
    fn read_hpa(&mut self) -> Result<f64, PressureError>;
    /// For logs: which sensor.
    fn describe(&self) -> String;
}

impl PressureSource for super::IioPressure {
    fn read_hpa(&mut self) -> Result<f64, PressureError> {
        super::IioPressure::read_hpa(self)
    }

    fn describe(&self) -> String {
        format!("{} ({})", self.name(), self.dir().display())
    }
}

/// Opens (and reopens) the sensor.
pub type PressureFactory =
    Box<dyn FnMut() -> Result<Box<dyn PressureSource>, PressureError> + Send>;

/// What the consumer receives.
#[derive(Debug, Clone, PartialEq)]
pub enum PressureEvent {
    Sample(PressureSample),
    /// The sensor is missing or failed (sent once per outage).
    Lost {
        cause: String,
    },
    /// Readings flow again after a `Lost`.
    Back,
}

/// How the thread runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureThreadSpec {
    /// Time between two readings.
    pub period: Duration,
    pub backoff: BackoffSpec,
}

#[derive(Debug, Default)]
struct State {
    queue: VecDeque<PressureEvent>,
    stop: bool,
    dropped: u64,
}

#[derive(Debug, Default)]
struct Shared {
    state: Mutex<State>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // Every update is a single push or pop: a panic cannot leave the
        // state half-changed, so poisoning is ignored.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Sleep up to `d`; false if a stop was requested.
    fn sleep(&self, d: Duration) -> bool {
        let guard = self.lock();
        let (guard, _) = self
            .changed
            .wait_timeout_while(guard, d, |s| !s.stop)
            .unwrap_or_else(|p| p.into_inner());
        !guard.stop
    }

    fn push(&self, event: PressureEvent) {
        let mut s = self.lock();
        let is_sample = matches!(event, PressureEvent::Sample(_));
        let count = s
            .queue
            .iter()
            .filter(|e| matches!(e, PressureEvent::Sample(_)) == is_sample)
            .count();
        let cap = if is_sample {
            MAX_QUEUED_SAMPLES
        } else {
            MAX_STATUS_EVENTS
        };
        if count >= cap
            && let Some(pos) = s
                .queue
                .iter()
                .position(|e| matches!(e, PressureEvent::Sample(_)) == is_sample)
        {
            s.queue.remove(pos);
            if is_sample {
                s.dropped += 1;
            }
        }
        s.queue.push_back(event);
    }
}

/// The consumer's end; dropping it stops and joins the thread.
#[derive(Debug)]
pub struct PressureThread {
    shared: Arc<Shared>,
    join: Option<JoinHandle<()>>,
}

impl PressureThread {
    /// Start reading; the thread opens the sensor itself through `factory`,
    /// so a sensor missing at start-up is a `Lost` event, not an error here.
    pub fn spawn(
        factory: PressureFactory,
        spec: PressureThreadSpec,
        origin: Instant,
    ) -> Result<PressureThread, PressureError> {
        let shared = Arc::new(Shared::default());
        let inner = Arc::clone(&shared);
        let join = std::thread::Builder::new()
            .name("pressure".into())
            .spawn(move || run(&inner, factory, spec, origin))
            .map_err(PressureError::Spawn)?;
        Ok(PressureThread {
            shared,
            join: Some(join),
        })
    }

    /// The next unread event, if any (never waits).
    pub fn try_recv(&self) -> Option<PressureEvent> {
        self.shared.lock().queue.pop_front()
    }

    /// Every unread event, in order.
    pub fn drain(&self) -> Vec<PressureEvent> {
        self.shared.lock().queue.drain(..).collect()
    }

    /// Samples replaced before they were read.
    pub fn dropped(&self) -> u64 {
        self.shared.lock().dropped
    }
}

impl Drop for PressureThread {
    fn drop(&mut self) {
        self.shared.lock().stop = true;
        self.shared.changed.notify_all();
        if let Some(join) = self.join.take()
            && join.join().is_err()
        {
            tracing::error!("the pressure thread could not be joined");
        }
    }
}

fn run(shared: &Shared, mut factory: PressureFactory, spec: PressureThreadSpec, origin: Instant) {
    let mut backoff = Backoff::new(spec.backoff);
    let mut source: Option<Box<dyn PressureSource>> = None;
    let mut lost = false;
    loop {
        let result = match source.as_mut() {
            Some(s) => s.read_hpa(),
            None => match factory() {
                Ok(s) => {
                    info!(sensor = %s.describe(), "barometer opened");
                    source.insert(s).read_hpa()
                }
                Err(e) => Err(e),
            },
        };
        let pause = match result {
            Ok(hpa) => {
                if lost {
                    lost = false;
                    info!("barometer back");
                    shared.push(PressureEvent::Back);
                }
                backoff.reset();
                let t = origin.elapsed().as_secs_f64();
                shared.push(PressureEvent::Sample(PressureSample { t, hpa }));
                spec.period
            }
            Err(err) => {
                source = None;
                let delay = backoff.next_delay();
                warn!(cause = %err, retry_in_ms = delay.as_millis() as u64, "barometer unavailable");
                if !lost {
                    lost = true;
                    shared.push(PressureEvent::Lost {
                        cause: err.to_string(),
                    });
                }
                delay
            }
        };
        if !shared.sleep(pause) {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// Reads `good` values, then fails until reopened `reopen_after` times.
    struct Scripted {
        left: usize,
    }

    impl PressureSource for Scripted {
        fn read_hpa(&mut self) -> Result<f64, PressureError> {
            if self.left == 0 {
                return Err(PressureError::Read {
                    path: PathBuf::from("/sys/bus/iio/devices/iio:device0/in_pressure_input"),
                    source: std::io::Error::from_raw_os_error(5), // EIO
                });
            }
            self.left -= 1;
            Ok(1000.0)
        }

        fn describe(&self) -> String {
            "scripted".into()
        }
    }

    fn fast() -> PressureThreadSpec {
        PressureThreadSpec {
            period: Duration::from_millis(1),
            backoff: BackoffSpec {
                min: Duration::from_millis(1),
                max: Duration::from_millis(2),
            },
        }
    }

    fn wait_for(
        thread: &PressureThread,
        mut done: impl FnMut(&[PressureEvent]) -> bool,
    ) -> Vec<PressureEvent> {
        let mut seen = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline && !done(&seen) {
            seen.extend(thread.drain());
            std::thread::sleep(Duration::from_millis(1));
        }
        seen
    }

    #[test]
    fn a_sensor_dying_mid_run_is_lost_once_then_back_after_reopening() {
        // Opening 1: three readings then EIO for ever; openings 2-4: missing;
        // opening 5: readings again.
        let openings = Arc::new(AtomicUsize::new(0));
        let n = Arc::clone(&openings);
        let factory: PressureFactory = Box::new(move || {
            let k = n.fetch_add(1, Ordering::SeqCst) + 1;
            match k {
                1 => Ok(Box::new(Scripted { left: 3 }) as Box<dyn PressureSource>),
                2..=4 => Err(PressureError::NotFound {
                    root: "/sys/bus/iio/devices".into(),
                    wanted: "named \"bmp280\"".into(),
                    seen: "none".into(),
                }),
                _ => Ok(Box::new(Scripted { left: usize::MAX })),
            }
        });
        let thread = PressureThread::spawn(factory, fast(), Instant::now()).unwrap();
        let events = wait_for(&thread, |e| {
            e.contains(&PressureEvent::Back)
                && e.iter()
                    .filter(|x| matches!(x, PressureEvent::Sample(_)))
                    .count()
                    > 5
        });
        drop(thread);
        let status: Vec<&PressureEvent> = events
            .iter()
            .filter(|e| !matches!(e, PressureEvent::Sample(_)))
            .collect();
        assert_eq!(status.len(), 2, "{status:?}");
        let PressureEvent::Lost { cause } = status[0] else {
            panic!("{status:?}")
        };
        assert!(cause.contains("in_pressure_input"), "{cause}");
        assert_eq!(*status[1], PressureEvent::Back);
        // Three readings before the loss, in time order.
        let before: Vec<f64> = events
            .iter()
            .take_while(|e| matches!(e, PressureEvent::Sample(_)))
            .map(|e| match e {
                PressureEvent::Sample(s) => s.t,
                _ => 0.0,
            })
            .collect();
        assert_eq!(before.len(), 3);
        assert!(before.windows(2).all(|w| w[0] <= w[1]));
        assert!(openings.load(Ordering::SeqCst) >= 5);
    }

    /// Reads 0, 1, 2, ... (as hPa above 1000) for ever.
    struct Counting(u32);

    impl PressureSource for Counting {
        fn read_hpa(&mut self) -> Result<f64, PressureError> {
            self.0 += 1;
            Ok(1000.0 + f64::from(self.0 - 1))
        }

        fn describe(&self) -> String {
            "counting".into()
        }
    }

    #[test]
    fn unread_samples_are_bounded_and_the_newest_kept() {
        let factory: PressureFactory =
            Box::new(|| Ok(Box::new(Counting(0)) as Box<dyn PressureSource>));
        let thread = PressureThread::spawn(factory, fast(), Instant::now()).unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        while thread.dropped() < 20 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(2));
        }
        let events = thread.drain();
        drop(thread);
        let values: Vec<f64> = events
            .iter()
            .filter_map(|e| match e {
                PressureEvent::Sample(s) => Some(s.hpa - 1000.0),
                _ => None,
            })
            .collect();
        assert_eq!(values.len(), MAX_QUEUED_SAMPLES, "{values:?}");
        // The oldest were dropped: the kept ones are the latest, in order.
        assert!(values[0] >= 20.0, "{values:?}");
        assert!(values.windows(2).all(|w| w[1] == w[0] + 1.0), "{values:?}");
    }
}
