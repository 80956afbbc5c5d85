//! launch's termination flag against iceoryx2's signal bookkeeping (its own process: the
//! signal goes to the whole test binary).

use iceoryx2_bb_posix::process::Process;
use iceoryx2_bb_posix::signal::{Signal, SignalHandler};

#[test]
fn a_sigint_survives_iceoryx2_resetting_its_last_signal() {
    launch::signals::install();
    assert!(!launch::signals::termination_requested());
    Process::from_self().send_signal(Signal::Interrupt).unwrap();
    // A signal sent to the own process is delivered before kill() returns. Then what
    // creating zeroed shared memory does: iceoryx2 forgets the signal it captured.
    assert_eq!(SignalHandler::call_and_fetch(|| {}), None);
    assert!(SignalHandler::last_signal().is_none());
    assert!(launch::signals::termination_requested());
}
