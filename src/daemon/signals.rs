//! Unix signals as daemon inputs, wired once for the process by
//! [`super::run_blocking`]: SIGTERM and SIGINT end the run (the shutdown
//! future), SIGUSR1 asks "where am I?" and SIGHUP reloads the site (a
//! [`Signal`] on a channel).
//!
//! [`super::run`] only sees the future and the channel, so a test drives
//! the same branches with a oneshot and a sender of its own, without
//! signalling the whole test process.

use std::future::Future;

use anyhow::Context;
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc;

/// Queue of signals not yet handled: a burst of SIGHUPs is coalesced by
/// the reload slot anyway, so a few places are enough.
const SIGNAL_QUEUE: usize = 8;

/// A signal that asks the daemon to do something (rather than to stop).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// SIGUSR1: say the current place now.
    Where,
    /// SIGHUP: load the site again (or, while waiting for one, look again).
    Reload,
}

/// Completes on SIGTERM or SIGINT. If the handlers cannot be installed it
/// never completes (the process can still be killed), as before.
pub fn shutdown() -> impl Future<Output = ()> {
    let term = signal(SignalKind::terminate());
    let int = signal(SignalKind::interrupt());
    async move {
        match (term, int) {
            (Ok(mut t), Ok(mut i)) => {
                tokio::select! {
                    _ = t.recv() => tracing::info!("SIGTERM: shutting down"),
                    _ = i.recv() => tracing::info!("SIGINT: shutting down"),
                }
            }
            _ => std::future::pending::<()>().await,
        }
    }
}

/// SIGUSR1 and SIGHUP as [`Signal`]s, forwarded by a task until the
/// receiver is dropped. Must be called inside the runtime.
pub fn requests() -> anyhow::Result<mpsc::Receiver<Signal>> {
    let mut usr1 = signal(SignalKind::user_defined1()).context("cannot watch SIGUSR1")?;
    let mut hup = signal(SignalKind::hangup()).context("cannot watch SIGHUP")?;
    let (tx, rx) = mpsc::channel(SIGNAL_QUEUE);
    tokio::spawn(async move {
        loop {
            let signal = tokio::select! {
                _ = usr1.recv() => Signal::Where,
                _ = hup.recv() => Signal::Reload,
            };
            if tx.send(signal).await.is_err() {
                return;
            }
        }
    });
    Ok(rx)
}
