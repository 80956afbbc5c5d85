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

/// Fix the number of compute threads of this process and return it.
///
/// candle and rayon read `RAYON_NUM_THREADS` once, at their first use, so this must run
/// before any numeric work. An explicit `threads` (a `--threads` flag) wins; otherwise a
/// value already in the environment is kept; otherwise one thread.
pub fn set_compute_threads(threads: Option<usize>) -> usize {
    if let Some(n) = threads {
        let n = n.max(1);
        set_env("RAYON_NUM_THREADS", &n.to_string());
        return n;
    }
    match std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
    {
        Some(n) if n >= 1 => n,
        _ => {
            set_env("RAYON_NUM_THREADS", "1");
            1
        }
    }
}

#[allow(unsafe_code)]
fn set_env(key: &str, value: &str) {
    // SAFETY: only called from `set_compute_threads` during process start-up, before any
    // thread that reads the environment has been spawned.
    unsafe { std::env::set_var(key, value) }
}
