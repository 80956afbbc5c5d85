//! Process set-up shared by every binary: logging and the compute thread count.

use std::sync::Once;

static LOGGING: Once = Once::new();

/// Install the `tracing` subscriber once (`RUST_LOG` filters, default `info`, to stderr).
///
/// Colour codes only on a terminal: stderr piped to a file or another program gets plain
/// text (a log a `grep` or a log shipper can read), and `NO_COLOR` set to anything non-empty
/// turns them off on a terminal too ([`log_colours`]).
pub fn init_logging() {
    LOGGING.call_once(|| {
        let filter = tracing_subscriber::EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
        let ansi = log_colours(
            std::io::IsTerminal::is_terminal(&std::io::stderr()),
            std::env::var_os("NO_COLOR").as_deref(),
        );
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_ansi(ansi)
            .try_init();
    });
}

/// Whether log lines carry ANSI colour codes: only when the output is a terminal and
/// `NO_COLOR` (<https://no-color.org>) is unset or empty.
pub fn log_colours(is_terminal: bool, no_color: Option<&std::ffi::OsStr>) -> bool {
    is_terminal && no_color.is_none_or(|v| v.is_empty())
}

/// Fix the number of compute threads of this process and return it.
///
/// candle and rayon read `RAYON_NUM_THREADS` once, at their first use, so this must run
/// before any numeric work. An explicit `threads` (a `--threads` flag) wins; otherwise a
/// value already in the environment is kept; otherwise one thread. It also sets candle's
/// pool spin limit (`CANDLE_BARRIER_POOL_SPIN_LIMIT`, unless set) and makes glibc keep freed
/// buffers for reuse (see `keep_freed_buffers`), both measured in `bench/RESULTS.md`, the direct-convolution round.
pub fn set_compute_threads(threads: Option<usize>) -> usize {
    keep_freed_buffers();
    if std::env::var_os(CANDLE_SPIN).is_none() {
        set_env(CANDLE_SPIN, CANDLE_SPIN_LIMIT);
    }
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

/// candle 0.11's own thread pool (its element-wise ops) spins this many times before parking.
const CANDLE_SPIN: &str = "CANDLE_BARRIER_POOL_SPIN_LIMIT";

/// The spin limit set unless the environment has one: candle's default (25,000) keeps its
/// worker spinning between operations, taking a core from the convolution workers on a
/// 2-core machine. Measured before this was built in, by setting the variable by hand
/// (`completion-server --threads 2 bench-nets --child --nets completion --sizes 128
/// --batches 8 --backends fast --iters 4`): a training step 248 → 231 ms with this alone.
/// The same command with `CANDLE_BARRIER_POOL_SPIN_LIMIT=25000` times candle's default.
const CANDLE_SPIN_LIMIT: &str = "100";

/// Keep freed buffers in the process's heap for reuse (glibc only).
///
/// By default glibc serves such allocations with `mmap` and returns them with `munmap` on
/// free: every feature map and gradient of every step is then page-faulted and zeroed by the
/// kernel again, and each `munmap` interrupts the other threads to flush their TLBs. With the
/// threshold fixed at 32 MiB and no trimming the heap keeps them (peak memory is kept, not
/// returned). Measured before this was built in, with the same settings as
/// `GLIBC_TUNABLES=glibc.malloc.mmap_threshold=33554432:glibc.malloc.trim_threshold=4294967295`
/// and the command of [`CANDLE_SPIN_LIMIT`]: 248 → 220 ms on 2 threads, 321 → 304 ms on 1.
///
/// Buffers above 32 MiB (the largest threshold glibc accepts) are kept too: `mmap` is not
/// used at all (`M_MMAP_MAX` 0), so they come from the heap and stay there. At the paper
/// preset a batch-32 feature map is 64 MiB; measured with the same setting as
/// `GLIBC_TUNABLES=glibc.malloc.mmap_max=0` (`actor bench run --preset paper --count 1
/// --steps 8 --updates 3 --fast-only`, 1 thread, alternating): a double-DQN update 1,942 /
/// 1,893 → 1,301 / 1,279 ms; the default preset's buffers are under 32 MiB (unchanged).
#[allow(unsafe_code)]
fn keep_freed_buffers() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only changes allocator parameters; it is called at process start-up,
    // and glibc serialises it with the allocator's own locks.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_MMAP_MAX, 0);
    }
}

#[allow(unsafe_code)]
fn set_env(key: &str, value: &str) {
    // SAFETY: only called from `set_compute_threads` during process start-up, before any
    // thread that reads the environment has been spawned.
    unsafe { std::env::set_var(key, value) }
}

/// Run `f` on a worker thread of the global rayon pool (the pool candle and the custom ops
/// split their loops over) when this process computes on more than one thread, else on the
/// calling thread.
///
/// Called from a thread outside the pool, every parallel loop inside `f` hands its pieces to
/// the pool's workers and sleeps until they are done: two futex hand-offs per operation.
/// From inside the pool the calling worker takes a share itself and the other worker steals
/// the rest. Measured on 2 threads (`completion-server bench-nets --thread-counts 2
/// --backends fast --sizes 64,128 --batches 1,8`, with and without `--caller-thread`):
/// batch-8 training steps 12–25 % faster in 7 of 8 paired runs, batch-1 inference unchanged.
pub fn on_compute_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if candle_core::utils::get_num_threads() > 1 && rayon::current_thread_index().is_none() {
        rayon::scope(|_| f())
    } else {
        f()
    }
}

/// CPU time this thread has used, in seconds (`CLOCK_THREAD_CPUTIME_ID`; wall time where the
/// platform has no such clock). Unlike wall time it does not grow while other processes hold
/// the cores, so single-threaded benchmarks on a shared machine can time their work with it.
#[allow(unsafe_code)]
pub fn thread_cpu_seconds() -> f64 {
    #[cfg(unix)]
    {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; the call only writes it.
        if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } == 0 {
            return ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9;
        }
    }
    use std::sync::OnceLock;
    static START: OnceLock<std::time::Instant> = OnceLock::new();
    START
        .get_or_init(std::time::Instant::now)
        .elapsed()
        .as_secs_f64()
}

#[cfg(test)]
mod tests {
    use super::{log_colours, thread_cpu_seconds};
    use std::ffi::OsStr;

    /// Colour only on a terminal, and never with a non-empty `NO_COLOR`.
    #[test]
    fn logs_are_coloured_only_on_a_terminal_without_no_color() {
        assert!(log_colours(true, None));
        assert!(log_colours(true, Some(OsStr::new(""))));
        assert!(!log_colours(true, Some(OsStr::new("1"))));
        assert!(!log_colours(false, None));
        assert!(!log_colours(false, Some(OsStr::new(""))));
    }

    /// The thread's CPU clock grows with work done and not with time spent asleep.
    #[test]
    fn the_thread_cpu_clock_counts_work_not_sleep() {
        let t0 = thread_cpu_seconds();
        std::thread::sleep(std::time::Duration::from_millis(200));
        let slept = thread_cpu_seconds() - t0;
        assert!(slept < 0.1, "200 ms asleep counted {slept} s of CPU");
        let t1 = thread_cpu_seconds();
        let start = std::time::Instant::now();
        let mut x = 1u64;
        while start.elapsed().as_millis() < 100 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
        let worked = thread_cpu_seconds() - t1;
        assert!(worked > 0.0, "100 ms of work counted {worked} s of CPU");
    }
}

/// What a single-threaded benchmark times its stages with (`--clock wall|cpu`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    /// Elapsed (wall) time.
    Wall,
    /// This thread's CPU time ([`thread_cpu_seconds`]): with 1 compute thread every stage runs
    /// on the timing thread, and other processes on the cores do not inflate it.
    Cpu,
}

impl Clock {
    /// A reading in seconds (wall: since `origin`; cpu: from the thread's start).
    pub fn seconds(self, origin: std::time::Instant) -> f64 {
        match self {
            Clock::Wall => origin.elapsed().as_secs_f64(),
            Clock::Cpu => thread_cpu_seconds(),
        }
    }

    /// `wall` or `thread CPU`, for a table's caption.
    pub fn describe(self) -> &'static str {
        match self {
            Clock::Wall => "wall",
            Clock::Cpu => "thread CPU",
        }
    }
}

impl std::str::FromStr for Clock {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "wall" => Ok(Clock::Wall),
            "cpu" => Ok(Clock::Cpu),
            other => Err(format!("clock {other:?}: expected wall or cpu")),
        }
    }
}
