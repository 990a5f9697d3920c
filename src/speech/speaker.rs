//! The `speech` thread and its handle, [`Speaker`].
//!
//! Synthesis and playback are blocking and never finish (the daemon talks
//! for as long as it runs), so they get a dedicated, named `std::thread`
//! rather than tokio's `spawn_blocking`, which is for work that ends.
//!
//! # Invariants
//! - [`Speaker::say`] never blocks: it takes a mutex that the speech thread
//!   holds only to move an utterance in or out, never while speaking.
//! - At most one utterance waits. A newer one replaces it (counted as
//!   `superseded`): for navigation only the latest answer matters, so stale
//!   messages are dropped, not queued.
//! - An utterance older than `max_age` when its turn comes is dropped
//!   (counted as `stale`, reported as [`SpeechOutcome::Stale`]).
//! - Every utterance the thread takes out of the slot produces exactly one
//!   [`SpeechReport`], delivered to the caller's callback on the speech thread.
//! - Dropping the [`Speaker`] closes the slot, lets the thread finish the
//!   current utterance and a still-fresh pending one (so a last "camera
//!   lost" is heard), and joins it (cf. librespot's `Player`).

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::sink::{Delivery, Prosody, SpeechSink};
use super::{SpeechError, SpeechSpec, Utterance};

/// What became of one utterance the speech thread took up.
#[derive(Debug, Clone)]
pub enum SpeechOutcome {
    /// It was said.
    Spoken {
        /// From `created_at` until the speech thread took it up.
        waited: Duration,
        /// Time spent synthesising (and recording).
        synthesis: Duration,
        /// Length of the audio, if the backend produced any.
        audio: Option<Duration>,
        /// How it reached the user.
        delivery: Delivery,
        /// The WAV file, if recorded.
        wav: Option<PathBuf>,
    },
    /// It was older than `max_age` when its turn came, and was dropped.
    Stale {
        /// Its age at that moment.
        age: Duration,
    },
    /// The synthesiser or the text output failed.
    Failed { error: SpeechError },
}

/// One utterance and what became of it; see [`Speaker::spawn`].
#[derive(Debug, Clone)]
pub struct SpeechReport {
    pub utterance: Utterance,
    pub outcome: SpeechOutcome,
}

/// Counters since the speaker started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SpeakerStats {
    /// Calls to [`Speaker::say`].
    pub said: u64,
    /// Utterances replaced in the slot by a newer one before their turn.
    pub superseded: u64,
    /// Utterances dropped for being older than `max_age`.
    pub stale: u64,
    /// Utterances said (whether or not a sound device played them).
    pub spoken: u64,
    /// Utterances whose synthesis or output failed.
    pub failed: u64,
}

#[derive(Default)]
struct Counters {
    said: AtomicU64,
    superseded: AtomicU64,
    stale: AtomicU64,
    spoken: AtomicU64,
    failed: AtomicU64,
}

struct Slot {
    pending: Option<Utterance>,
    closed: bool,
}

struct Shared {
    slot: Mutex<Slot>,
    wake: Condvar,
    counters: Counters,
    /// A new rate and volume, applied before the next utterance.
    prosody: Mutex<Option<Prosody>>,
}

impl Shared {
    /// The slot, even if a panicking thread poisoned the mutex: its data (an
    /// `Option` and a `bool`) is consistent after any single assignment.
    fn slot(&self) -> MutexGuard<'_, Slot> {
        self.slot.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// Handle on the `speech` thread. `say` from anywhere; drop to stop.
pub struct Speaker {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Speaker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Speaker")
            .field("stats", &self.stats())
            .finish()
    }
}

impl Speaker {
    /// Start the `speech` thread, which owns `sink` from now on.
    ///
    /// `on_report` runs on the speech thread once per utterance taken up
    /// (see [`SpeechReport`]); it must not block: forward with `try_send`
    /// (a `std::sync::mpsc::SyncSender` or a tokio channel).
    pub fn spawn(
        sink: Box<dyn SpeechSink>,
        spec: &SpeechSpec,
        on_report: impl FnMut(SpeechReport) + Send + 'static,
    ) -> Result<Speaker, SpeechError> {
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                pending: None,
                closed: false,
            }),
            wake: Condvar::new(),
            counters: Counters::default(),
            prosody: Mutex::new(None),
        });
        let max_age = spec.max_age;
        let thread_shared = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("speech".into())
            .spawn(move || run(sink, &thread_shared, max_age, on_report))
            .map_err(|e| SpeechError::Thread(e.into()))?;
        Ok(Speaker {
            shared,
            thread: Some(thread),
        })
    }

    /// Queue `utterance`, replacing any still pending. Never blocks.
    pub fn say(&self, utterance: Utterance) {
        self.shared.counters.said.fetch_add(1, Ordering::Relaxed);
        let replaced = {
            let mut slot = self.shared.slot();
            if slot.closed {
                return;
            }
            slot.pending.replace(utterance)
        };
        self.shared.wake.notify_one();
        if let Some(old) = replaced {
            self.shared
                .counters
                .superseded
                .fetch_add(1, Ordering::Relaxed);
            tracing::trace!(text = %old.text, "superseded before it was said");
        }
    }

    /// Say the next utterances at `prosody` (a wearer pressed "louder").
    /// Never blocks; the utterance being spoken finishes as it began.
    pub fn set_prosody(&self, prosody: Prosody) {
        *self
            .shared
            .prosody
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = Some(prosody);
    }

    /// Counters so far.
    pub fn stats(&self) -> SpeakerStats {
        let c = &self.shared.counters;
        SpeakerStats {
            said: c.said.load(Ordering::Relaxed),
            superseded: c.superseded.load(Ordering::Relaxed),
            stale: c.stale.load(Ordering::Relaxed),
            spoken: c.spoken.load(Ordering::Relaxed),
            failed: c.failed.load(Ordering::Relaxed),
        }
    }
}

impl Drop for Speaker {
    fn drop(&mut self) {
        self.shared.slot().closed = true;
        self.shared.wake.notify_one();
        if let Some(thread) = self.thread.take()
            && thread.join().is_err()
        {
            tracing::error!("the speech thread panicked");
        }
    }
}

/// The speech thread's loop: wait for an utterance, say it, report.
fn run(
    mut sink: Box<dyn SpeechSink>,
    shared: &Shared,
    max_age: Duration,
    mut on_report: impl FnMut(SpeechReport),
) {
    tracing::debug!(sink = sink.name(), "speech thread started");
    loop {
        let utterance = {
            let mut slot = shared.slot();
            while slot.pending.is_none() && !slot.closed {
                slot = shared
                    .wake
                    .wait(slot)
                    .unwrap_or_else(PoisonError::into_inner);
            }
            match slot.pending.take() {
                Some(u) => u,
                None => break, // closed and nothing left
            }
        };
        let prosody = shared
            .prosody
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        if let Some(p) = prosody
            && let Err(e) = sink.set_prosody(p)
        {
            tracing::warn!(cause = %e, rate = p.rate, volume = p.volume, "cannot change the rate or volume");
        }
        let outcome = say_one(sink.as_mut(), &utterance, max_age, &shared.counters);
        on_report(SpeechReport { utterance, outcome });
    }
    tracing::debug!("speech thread stopped");
}

fn say_one(
    sink: &mut dyn SpeechSink,
    u: &Utterance,
    max_age: Duration,
    counters: &Counters,
) -> SpeechOutcome {
    let waited = u.created_at.elapsed();
    if waited > max_age {
        counters.stale.fetch_add(1, Ordering::Relaxed);
        tracing::debug!(text = %u.text, age_ms = waited.as_millis(), "dropped a stale utterance");
        return SpeechOutcome::Stale { age: waited };
    }
    let started = Instant::now();
    let result = sink.render(u).and_then(|rendered| {
        let synthesis = started.elapsed();
        let delivery = sink.deliver(u, &rendered)?;
        Ok(SpeechOutcome::Spoken {
            waited,
            synthesis,
            audio: rendered.audio.as_ref().map(super::Pcm::duration),
            delivery,
            wav: rendered.wav,
        })
    });
    match result {
        Ok(spoken) => {
            counters.spoken.fetch_add(1, Ordering::Relaxed);
            spoken
        }
        Err(error) => {
            counters.failed.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(cause = %error, text = %u.text, "could not say the utterance");
            SpeechOutcome::Failed { error }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::speech::sink::Rendered;
    use crate::speech::{SpeechOptions, UtteranceKind};
    use std::sync::mpsc;

    /// A sink that signals when it starts an utterance and then waits for
    /// the test to release it: deterministic "slow" playback.
    struct Gated {
        started: mpsc::SyncSender<String>,
        release: mpsc::Receiver<()>,
    }

    impl SpeechSink for Gated {
        fn name(&self) -> &str {
            "gated"
        }
        fn render(&mut self, _: &Utterance) -> Result<Rendered, SpeechError> {
            Ok(Rendered::default())
        }
        fn deliver(&mut self, u: &Utterance, _: &Rendered) -> Result<Delivery, SpeechError> {
            let _ = self.started.send(u.text.clone());
            let _ = self.release.recv();
            Ok(Delivery::Text)
        }
    }

    struct Harness {
        speaker: Speaker,
        started: mpsc::Receiver<String>,
        release: mpsc::SyncSender<()>,
        reports: mpsc::Receiver<SpeechReport>,
    }

    fn harness() -> Harness {
        let (started_tx, started) = mpsc::sync_channel(16);
        let (release, release_rx) = mpsc::sync_channel(16);
        let (report_tx, reports) = mpsc::sync_channel(16);
        let sink = Gated {
            started: started_tx,
            release: release_rx,
        };
        let spec = SpeechOptions::default().validate().unwrap();
        let speaker = Speaker::spawn(Box::new(sink), &spec, move |r| {
            let _ = report_tx.try_send(r);
        })
        .unwrap();
        Harness {
            speaker,
            started,
            release,
            reports,
        }
    }

    fn say(text: &str) -> Utterance {
        Utterance::new(UtteranceKind::Place, text)
    }

    const WAIT: Duration = Duration::from_secs(10);

    #[test]
    fn say_returns_at_once_and_a_burst_keeps_only_the_newest() {
        let h = harness();
        h.speaker.say(say("first"));
        assert_eq!(h.started.recv_timeout(WAIT).unwrap(), "first");
        // The sink is now busy "playing" until released.
        let t = Instant::now();
        for i in 1..=5 {
            h.speaker.say(say(&format!("burst {i}")));
        }
        let elapsed = t.elapsed();
        assert!(
            elapsed < Duration::from_millis(50),
            "5 calls to say took {elapsed:?}"
        );
        h.release.send(()).unwrap();
        assert_eq!(h.started.recv_timeout(WAIT).unwrap(), "burst 5");
        h.release.send(()).unwrap();
        let texts: Vec<_> = (0..2)
            .map(|_| h.reports.recv_timeout(WAIT).unwrap().utterance.text)
            .collect();
        assert_eq!(texts, ["first", "burst 5"]);
        let stats = h.speaker.stats();
        assert_eq!(
            stats,
            SpeakerStats {
                said: 6,
                superseded: 4,
                stale: 0,
                spoken: 2,
                failed: 0
            }
        );
    }

    #[test]
    fn stale_utterances_are_dropped_reported_and_counted() {
        let h = harness();
        let mut old = say("long ago");
        old.created_at = Instant::now().checked_sub(Duration::from_secs(10)).unwrap();
        h.speaker.say(old);
        let report = h.reports.recv_timeout(WAIT).unwrap();
        assert_eq!(report.utterance.text, "long ago");
        let SpeechOutcome::Stale { age } = report.outcome else {
            panic!("expected stale, got {:?}", report.outcome);
        };
        assert!(age >= Duration::from_secs(10));
        assert_eq!(h.speaker.stats().stale, 1);
        // A fresh one after it is still said.
        h.speaker.say(say("now"));
        assert_eq!(h.started.recv_timeout(WAIT).unwrap(), "now");
        h.release.send(()).unwrap();
        assert!(matches!(
            h.reports.recv_timeout(WAIT).unwrap().outcome,
            SpeechOutcome::Spoken {
                delivery: Delivery::Text,
                ..
            }
        ));
    }

    #[test]
    fn drop_speaks_the_pending_one_then_joins() {
        let h = harness();
        h.speaker.say(say("first"));
        assert_eq!(h.started.recv_timeout(WAIT).unwrap(), "first");
        h.speaker.say(say("last words"));
        // Release both utterances up front; drop must then return.
        h.release.send(()).unwrap();
        h.release.send(()).unwrap();
        drop(h.speaker);
        let texts: Vec<_> = h.reports.try_iter().map(|r| r.utterance.text).collect();
        assert_eq!(texts, ["first", "last words"]);
        let started_later: Vec<_> = h.started.try_iter().collect();
        assert_eq!(started_later, ["last words"]);
    }

    #[test]
    fn failures_are_reported_and_the_thread_goes_on() {
        struct Broken;
        impl SpeechSink for Broken {
            fn name(&self) -> &str {
                "broken"
            }
            fn render(&mut self, u: &Utterance) -> Result<Rendered, SpeechError> {
                Err(SpeechError::InvalidText {
                    text: u.text.clone(),
                })
            }
            fn deliver(&mut self, _: &Utterance, _: &Rendered) -> Result<Delivery, SpeechError> {
                Ok(Delivery::Text)
            }
        }
        let (tx, rx) = mpsc::sync_channel(4);
        let spec = SpeechSpec::default();
        let speaker = Speaker::spawn(Box::new(Broken), &spec, move |r| {
            let _ = tx.try_send(r);
        })
        .unwrap();
        speaker.say(say("one"));
        let r = rx.recv_timeout(WAIT).unwrap();
        assert!(matches!(r.outcome, SpeechOutcome::Failed { .. }));
        speaker.say(say("two"));
        assert_eq!(rx.recv_timeout(WAIT).unwrap().utterance.text, "two");
        assert_eq!(speaker.stats().failed, 2);
    }

    #[test]
    fn the_thread_is_named_speech() {
        struct Name(mpsc::SyncSender<Option<String>>);
        impl SpeechSink for Name {
            fn name(&self) -> &str {
                "name"
            }
            fn render(&mut self, _: &Utterance) -> Result<Rendered, SpeechError> {
                let _ = self
                    .0
                    .send(std::thread::current().name().map(str::to_owned));
                Ok(Rendered::default())
            }
            fn deliver(&mut self, _: &Utterance, _: &Rendered) -> Result<Delivery, SpeechError> {
                Ok(Delivery::Text)
            }
        }
        let (tx, rx) = mpsc::sync_channel(1);
        let speaker = Speaker::spawn(Box::new(Name(tx)), &SpeechSpec::default(), |_| {}).unwrap();
        speaker.say(say("x"));
        assert_eq!(rx.recv_timeout(WAIT).unwrap().as_deref(), Some("speech"));
    }
}
