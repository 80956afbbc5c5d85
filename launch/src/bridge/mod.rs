//! The bridge between hosts (`launch bridge`): forwards one run's iceoryx2 services between
//! the host's shared memory and Zenoh, so actors on other hosts feed the learner of the head
//! host. Zero-copy stays inside each host; across hosts the bytes are the documented layouts
//! ([`sscnav_common::ipc::wire`]), unchanged.
//!
//! | direction | service | Zenoh key |
//! |---|---|---|
//! | actor host → head | transitions (header + compact state) | `sscnav/<run>/transitions` |
//! | actor host → head | episode results | `sscnav/<run>/episode-results` |
//! | actor host → head | actors' heartbeats, the bridge's own | `sscnav/<run>/heartbeats/to-head` |
//! | head → actor hosts | Q-network weights (every broadcast) | `sscnav/<run>/weights` |
//! | head → actor hosts | the latest weights, on request (a late joiner) | `sscnav/<run>/weights/latest` (queryable) |
//! | head → actor hosts | the learner's heartbeats (the actor hosts end with it) | `sscnav/<run>/heartbeats/to-actors` |
//!
//! The head's bridge is a Zenoh router listening on one endpoint; an actor host's bridge is a
//! Zenoh client connecting to it. Over `tls/` both present certificates of the run's own
//! authority ([`tls`], mutual TLS): the traffic is encrypted, and a process without a
//! certificate of the run can neither inject transitions nor read weights. Over `tcp/`
//! (a trusted network) they authenticate with Zenoh's user / password ([`credentials`]) in
//! clear text. Multicast and gossip scouting are off: a bridge talks to exactly the endpoint
//! it is given.
//!
//! Loss is accounted as on one host: the actor host's bridge publishes with Zenoh's
//! congestion control `Drop` (a slow link drops, an actor never blocks), and the learner
//! counts the gaps in each actor's sequence numbers. An actor host's bridge that loses the
//! head for [`LINK_LOST_AFTER`] exits with an error, so its `launch actors` restarts it and
//! it reconnects.

pub mod credentials;
mod head;
mod remote;
pub mod tls;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use sscnav_common::ipc::RunPrefix;
use sscnav_common::ipc::heartbeat::{Heartbeat, ProcessKind};
use sscnav_common::ipc::services::Channel;
use zenoh::Wait;

pub use head::run_head;
pub use remote::run_remote;

/// An actor host's bridge that has seen no router (the head) for this long exits (its
/// launch restarts it, and the restarted bridge connects again).
pub const LINK_LOST_AFTER: Duration = Duration::from_secs(5);

/// How long an actor host's bridge tries to reach the head when it starts.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// Messages a bridge takes from one Zenoh subscription before it looks at the others.
const DRAIN_AT_MOST: usize = 512;

/// Samples a Zenoh subscription buffers before it pushes back on the link.
const ZENOH_QUEUE: usize = 1024;

/// Which end of the link a bridge is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Side {
    /// The head host (learner, completion server): listens.
    Head,
    /// An actor host: connects to the head.
    Actors,
}

/// How the bridges of a run authenticate each other: the transport of the endpoint decides.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Auth {
    /// `tcp/`: the run's user / password file (clear text on the wire).
    Password(PathBuf),
    /// `tls/`: a directory of certificates ([`tls::HostFiles`]): the head's `<run dir>/tls/`,
    /// or what `launch certs` issued an actor host.
    Certificates(PathBuf),
}

impl Auth {
    /// The authentication an endpoint's transport uses, from the files given for it (a
    /// [`ConfigError`](sscnav_common::exit::ConfigError) naming the missing option otherwise).
    pub fn for_endpoint(
        endpoint: &str,
        credentials: Option<&std::path::Path>,
        certs: Option<&std::path::Path>,
    ) -> anyhow::Result<Auth> {
        let refuse =
            |m: String| -> anyhow::Result<Auth> { Err(sscnav_common::exit::ConfigError(m).into()) };
        match (tls::is_tls(endpoint), credentials, certs) {
            (false, Some(c), None) => Ok(Auth::Password(c.to_path_buf())),
            (true, None, Some(d)) => Ok(Auth::Certificates(d.to_path_buf())),
            (false, _, Some(_)) => refuse(format!(
                "--certs is for a tls/ endpoint; {endpoint} is tcp/ (user / password: --credentials FILE)"
            )),
            (false, None, None) => refuse(format!(
                "{endpoint} needs the run's credentials: --credentials FILE (the head's <run dir>/bridge-credentials)"
            )),
            (true, Some(_), _) => refuse(format!(
                "--credentials is for a tcp/ endpoint; {endpoint} is tls/ (certificates: --certs DIR, from `launch certs`)"
            )),
            (true, None, None) => refuse(format!(
                "{endpoint} needs this host's certificates: --certs DIR (made on the head by `launch certs RUN_DIR --host NAME --out DIR`)"
            )),
        }
    }

    /// What the bridge's error messages name: the credentials file or the directory.
    pub fn path(&self) -> &std::path::Path {
        match self {
            Auth::Password(p) | Auth::Certificates(p) => p,
        }
    }
}

/// What a bridge needs to run.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// Which end.
    pub side: Side,
    /// The run's name (service names and Zenoh keys).
    pub run: String,
    /// This host's iceoryx2 prefix.
    pub prefix: RunPrefix,
    /// The head's endpoint: where the head listens, where actor hosts connect
    /// (`tcp/HOST:PORT` or `tls/HOST:PORT`).
    pub endpoint: String,
    /// How the two ends know each other.
    pub auth: Auth,
    /// Zenoh's link compression (both ends must enable it for it to apply).
    pub compression: bool,
    /// Heartbeat id of this bridge (the actor host's first actor id; 0 on the head).
    pub id: u32,
}

/// The Zenoh key of `channel` in run `run`, with an optional sub-key.
pub fn key(run: &str, channel: Channel, sub: Option<&str>) -> String {
    match sub {
        Some(s) => format!("{}/{s}", channel.service_name(run)),
        None => channel.service_name(run),
    }
}

/// Check an endpoint given on the command line or in a run file: `tcp/HOST:PORT` or
/// `tls/HOST:PORT`.
pub fn check_endpoint(endpoint: &str) -> anyhow::Result<()> {
    match sscnav_common::runfile::endpoint_problem(endpoint) {
        Some(p) => {
            Err(sscnav_common::exit::ConfigError(format!("endpoint {endpoint:?}: {p}")).into())
        }
        None => Ok(()),
    }
}

/// The Zenoh configuration shared by both ends: no scouting, no listening or connecting
/// beyond what the caller adds, compression as asked.
fn base_config(mode: &str, compression: bool) -> anyhow::Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let mut set = |k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("zenoh configuration {k} = {v}: {e}"))
    };
    set("mode", format!("{mode:?}"))?;
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    set("listen/endpoints", "[]".into())?;
    set("connect/endpoints", "[]".into())?;
    set(
        "transport/unicast/compression/enabled",
        compression.to_string(),
    )?;
    Ok(c)
}

/// The head's configuration: a router listening on `endpoint`, accepting only connections
/// with the run's user / password (`tcp/`) or with a client certificate of the run's
/// authority (`tls/`, mutual TLS).
pub fn head_config(cfg: &BridgeConfig) -> anyhow::Result<zenoh::Config> {
    check_endpoint(&cfg.endpoint)?;
    let mut c = base_config("router", cfg.compression)?;
    let mut entries = vec![("listen/endpoints", format!("[{:?}]", cfg.endpoint))];
    match &cfg.auth {
        Auth::Password(file) => {
            credentials::read(file)?;
            entries.push((
                "transport/auth/usrpwd/dictionary_file",
                format!("{:?}", file.display().to_string()),
            ));
        }
        Auth::Certificates(dir) => {
            let f = tls::HostFiles::in_dir(dir);
            entries.extend(tls_entries(&f, "listen"));
        }
    }
    for (k, v) in entries {
        c.insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("zenoh configuration {k} = {v}: {e}"))?;
    }
    Ok(c)
}

/// Zenoh's TLS settings for one end (`side`: `listen` on the head, `connect` on an actor
/// host): the run's authority, this host's certificate and key, mutual authentication.
fn tls_entries(f: &tls::HostFiles, side: &str) -> Vec<(&'static str, String)> {
    let path = |p: &std::path::Path| format!("{:?}", p.display().to_string());
    let (cert, key) = match side {
        "listen" => (
            "transport/link/tls/listen_certificate",
            "transport/link/tls/listen_private_key",
        ),
        _ => (
            "transport/link/tls/connect_certificate",
            "transport/link/tls/connect_private_key",
        ),
    };
    vec![
        ("transport/link/tls/root_ca_certificate", path(&f.ca)),
        (cert, path(&f.cert)),
        (key, path(&f.key)),
        ("transport/link/tls/enable_mtls", "true".into()),
    ]
}

/// An actor host's configuration: a client of the router at `endpoint`, presenting the
/// user / password of its credentials file (`tcp/`) or its certificate (`tls/`), giving up
/// after [`CONNECT_TIMEOUT`].
pub fn client_config(cfg: &BridgeConfig) -> anyhow::Result<zenoh::Config> {
    check_endpoint(&cfg.endpoint)?;
    let mut c = base_config("client", cfg.compression)?;
    for (k, v) in [
        ("connect/endpoints", format!("[{:?}]", cfg.endpoint)),
        (
            "connect/timeout_ms",
            CONNECT_TIMEOUT.as_millis().to_string(),
        ),
        ("connect/exit_on_failure", "true".into()),
    ] {
        c.insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("zenoh configuration {k} = {v}: {e}"))?;
    }
    match &cfg.auth {
        Auth::Password(file) => {
            let (user, password) = credentials::read(file)?;
            for (k, v) in [
                ("transport/auth/usrpwd/user", format!("{user:?}")),
                ("transport/auth/usrpwd/password", format!("{password:?}")),
            ] {
                c.insert_json5(k, &v).map_err(|e| {
                    // Never echo the password.
                    anyhow::anyhow!(
                        "zenoh configuration {k}: {}",
                        e.to_string().replace(&password, "…")
                    )
                })?;
            }
        }
        Auth::Certificates(dir) => {
            for (k, v) in tls_entries(&tls::HostFiles::in_dir(dir), "connect") {
                c.insert_json5(k, &v)
                    .map_err(|e| anyhow::anyhow!("zenoh configuration {k} = {v}: {e}"))?;
            }
        }
    }
    Ok(c)
}

/// Run a bridge until a termination request (SIGINT / SIGTERM), its supervisor's death, or
/// (actor side) the loss of the head.
pub fn run(cfg: &BridgeConfig) -> anyhow::Result<()> {
    // What the bridge was given: wrong now, wrong at every restart (exit code 78, which its
    // launch reports once instead of restarting it).
    let given = match (&cfg.auth, cfg.side) {
        (Auth::Password(file), _) => credentials::read(file).map(drop),
        (Auth::Certificates(dir), Side::Actors) => tls::HostFiles::in_dir(dir).check_client(),
        (Auth::Certificates(dir), Side::Head) => {
            let f = tls::HostFiles::in_dir(dir);
            [&f.ca, &f.cert, &f.key]
                .into_iter()
                .find(|p| !p.is_file())
                .map_or(Ok(()), |p| anyhow::bail!("{}: no such file", p.display()))
        }
    };
    check_endpoint(&cfg.endpoint)
        .and_then(|()| match (tls::is_tls(&cfg.endpoint), &cfg.auth) {
            (true, Auth::Certificates(_)) | (false, Auth::Password(_)) => Ok(()),
            _ => anyhow::bail!(
                "{}: the endpoint's transport and the files given for it differ",
                cfg.endpoint
            ),
        })
        .and_then(|()| given)
        .map_err(|e| sscnav_common::exit::ConfigError(format!("bridge: {e:#}")))?;
    match cfg.side {
        Side::Head => run_head(cfg),
        Side::Actors => run_remote(cfg),
    }
}

/// Zenoh's runtime pools for a bridge process: one worker thread each (its receive pool
/// defaults to 2). The value of `ZENOH_RUNTIME` in every bridge's environment.
pub const ZENOH_RUNTIME: &str = "(rx: (worker_threads: 1))";

/// Counters of a bridge, for its heartbeat and its last log line.
#[derive(Debug, Default)]
struct Counts {
    /// Transitions forwarded.
    transitions: u64,
    /// Other messages forwarded (results, heartbeats, weights).
    other: u64,
    /// Messages refused (not a layout of this build).
    refused: u64,
}

/// Count a message that is not a layout of this build (and say so, the first times).
fn refuse(c: &mut Counts, e: &anyhow::Error) {
    c.refused += 1;
    if c.refused <= 10 || c.refused.is_power_of_two() {
        tracing::warn!("refused a message ({} so far): {e:#}", c.refused);
    }
}

/// A bridge's own heartbeat, about once a second, with its forwarding rate.
#[derive(Debug)]
struct Beat {
    id: u32,
    seq: u64,
    last: Instant,
    rate_from: (Instant, u64),
    rate: f32,
}

impl Beat {
    fn new(id: u32) -> Beat {
        Beat {
            id,
            seq: 0,
            last: Instant::now() - Duration::from_secs(10),
            rate_from: (Instant::now(), 0),
            rate: 0.0,
        }
    }

    /// Whether a heartbeat is due.
    fn due(&self) -> bool {
        self.last.elapsed() >= Duration::from_secs(1)
    }

    /// The next heartbeat (`state`) with the counters of `c`.
    fn next(&mut self, c: &Counts, state: u8) -> Heartbeat {
        let dt = self.rate_from.0.elapsed().as_secs_f64();
        if dt > 0.5 {
            self.rate = ((c.transitions - self.rate_from.1) as f64 / dt) as f32;
            self.rate_from = (Instant::now(), c.transitions);
        }
        let mut hb = Heartbeat::new(ProcessKind::Bridge, self.id, self.seq, state);
        hb.transitions = c.transitions;
        hb.requests = c.other;
        hb.lost = c.refused;
        hb.rate = self.rate;
        self.seq += 1;
        self.last = Instant::now();
        hb
    }
}

/// A Zenoh subscription on `key` buffering [`ZENOH_QUEUE`] samples.
fn zenoh_subscriber(
    session: &zenoh::Session,
    key: String,
) -> anyhow::Result<
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
> {
    session
        .declare_subscriber(key.clone())
        .with(zenoh::handlers::FifoChannel::new(ZENOH_QUEUE))
        .wait()
        .map_err(|e| anyhow::anyhow!("bridge: subscribing to {key}: {e}"))
}

/// A Zenoh publisher on `key` with congestion control `cc`.
fn zenoh_publisher(
    session: &zenoh::Session,
    key: String,
    cc: zenoh::qos::CongestionControl,
) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    session
        .declare_publisher(key.clone())
        .congestion_control(cc)
        .wait()
        .map_err(|e| anyhow::anyhow!("bridge: declaring the publisher of {key}: {e}"))
}

/// Publish every fixed-size message waiting on `from` (Zenoh) into `to` (iceoryx2), refusing
/// what is not a layout of this build.
fn forward_fixed<T>(
    from: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    to: &iceoryx2::port::publisher::Publisher<iceoryx2::prelude::ipc::Service, T, ()>,
    c: &mut Counts,
) -> anyhow::Result<()>
where
    T: sscnav_common::ipc::wire::WireLayout
        + iceoryx2::prelude::ZeroCopySend
        + std::fmt::Debug
        + 'static,
{
    while let Ok(Some(s)) = from.try_recv() {
        match sscnav_common::ipc::wire::decode_exact::<T>(&s.payload().to_bytes()) {
            Ok(m) => {
                to.send_copy(m).map_err(|e| {
                    sscnav_common::ipc::IpcError::iceoryx(format!("sending a {}", T::NAME), e)
                })?;
                c.other += 1;
            }
            Err(e) => refuse(c, &e.into()),
        }
    }
    Ok(())
}

/// Whether the bridge's loop should end: a termination request reached its node, or the
/// launch that spawned it is gone.
fn should_stop(node: &iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>) -> bool {
    node.wait(Duration::ZERO).is_err() || sscnav_common::ipc::supervisor_gone()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_other_than_tcp_host_port_are_refused_by_name() {
        check_endpoint("tcp/127.0.0.1:7447").unwrap();
        check_endpoint("tcp/head.example:0").unwrap();
        check_endpoint("tls/10.0.0.5:7447").unwrap();
        for (bad, says) in [
            ("udp/127.0.0.1:7447", "only the TLS and TCP transports"),
            ("tcp/127.0.0.1", "no port"),
            ("tcp/:7447", "no host"),
            ("tls/10.0.0.5", "expected tls/HOST:PORT, found no port"),
            ("tcp/127.0.0.1:99999", "not 0..65535"),
        ] {
            let e = format!("{:#}", check_endpoint(bad).unwrap_err());
            assert!(e.contains(says) && e.contains(bad), "{bad}: {e}");
        }
    }

    #[test]
    fn keys_follow_the_service_names() {
        assert_eq!(
            key("r1", Channel::Transitions, None),
            "sscnav/r1/transitions"
        );
        assert_eq!(
            key("r1", Channel::Weights, Some("latest")),
            "sscnav/r1/weights/latest"
        );
    }
}
