//! Process set-up shared by every binary: logging and the compute thread count.

use std::sync::Once;

static LOGGING: Once = Once::new();

/// Install the `tracing` subscriber once (`RUST_LOG` filters, default `info`, to stderr).
pub fn init_logging() {
    LOGGING.call_once(|| {
        let filter = tracing_subscriber::EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .try_init();
    });
}

/// Fix the number of compute threads of this process.
///
/// candle and rayon read `RAYON_NUM_THREADS` once, at their first use, so this must run
/// before any numeric work; an explicit value already in the environment wins.
pub fn set_compute_threads(threads: usize) {
    let threads = threads.max(1);
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY-free: called at start-up before other threads exist.
        set_env("RAYON_NUM_THREADS", &threads.to_string());
    }
}

#[allow(unsafe_code)]
fn set_env(key: &str, value: &str) {
    // SAFETY: only called from `set_compute_threads` during process start-up, before any
    // thread that reads the environment has been spawned.
    unsafe { std::env::set_var(key, value) }
}
