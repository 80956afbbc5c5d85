//! SIGINT / SIGTERM to launch: a termination request the supervision loop polls.
//!
//! The flag is set inside the signal handler itself (`signal_hook::flag`), so a request can
//! never be lost. iceoryx2's POSIX layer keeps only the *last* captured signal and resets it
//! whenever it creates zeroed shared memory (`SignalHandler::call_and_fetch`): read back
//! through it, a terminal's Ctrl-C (which reaches launch and every child at once) was seen to
//! vanish, and launch then took its children's clean exits for a server to restart and a
//! learner that had finished its budget. iceoryx2's handlers are installed first (its
//! singleton registers them on first use and would replace ours), ours chain to them.
//! Children are exec'd, so they start with default handlers and set up their own.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

use iceoryx2_bb_posix::signal::SignalHandler;

/// The flag, created (and the handlers installed) by the first [`install`].
static REQUESTED: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// Install the handlers (call once, before spawning children; later calls do nothing).
pub fn install() {
    REQUESTED.get_or_init(|| {
        // iceoryx2's singleton first: a signal it already captured counts.
        let flag = Arc::new(AtomicBool::new(SignalHandler::termination_requested()));
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            if let Err(e) = signal_hook::flag::register(signal, Arc::clone(&flag)) {
                tracing::warn!("installing the handler of signal {signal}: {e}");
            }
        }
        flag
    });
}

/// Whether SIGINT or SIGTERM arrived since [`install`] (stays true once seen; false before
/// it).
pub fn termination_requested() -> bool {
    REQUESTED.get().is_some_and(|f| f.load(Ordering::SeqCst))
}
