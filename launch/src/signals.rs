//! SIGINT / SIGTERM to launch: a termination request the supervision loop polls.
//!
//! iceoryx2's POSIX layer installs a capturing handler (no allocation, no lock) for the
//! non-fatal signals on first use; the loop reads the last captured signal every cycle.
//! Children are exec'd, so they start with default handlers and set up their own.

use std::sync::atomic::{AtomicBool, Ordering};

use iceoryx2_bb_posix::signal::{NonFatalFetchableSignal, SignalHandler};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Install the capturing handlers (call once, before spawning children).
pub fn install() {
    // The first call installs the handlers; a signal already captured counts.
    poll();
}

/// Whether SIGINT or SIGTERM arrived since [`install`] (stays true once seen).
pub fn termination_requested() -> bool {
    poll();
    REQUESTED.load(Ordering::Relaxed)
}

fn poll() {
    if matches!(
        SignalHandler::last_signal(),
        Some(NonFatalFetchableSignal::Interrupt | NonFatalFetchableSignal::Terminate)
    ) {
        REQUESTED.store(true, Ordering::Relaxed);
    }
}
