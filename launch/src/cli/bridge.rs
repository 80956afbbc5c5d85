//! `launch bridge` (spawned by `launch train --listen` and `launch actors`): forward one
//! run's services between this host's iceoryx2 prefix and Zenoh (see [`crate::bridge`]).

use std::path::PathBuf;

use sscnav_common::ipc::RunPrefix;

use crate::bridge::{Auth, BridgeConfig, Side};

/// Arguments of `launch bridge`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Which end: `head` listens on the endpoint, `actors` connects to it.
    #[arg(long, value_enum)]
    pub side: Side,
    /// The run's name (`run.name`).
    #[arg(long)]
    pub run: String,
    /// This host's iceoryx2 prefix of the run.
    #[arg(long)]
    pub prefix: RunPrefix,
    /// The head's endpoint, `tcp/HOST:PORT` or `tls/HOST:PORT`.
    #[arg(long)]
    pub endpoint: String,
    /// `tcp/`: the run's credentials file (`user:password`; made by `launch train --listen`).
    #[arg(long)]
    pub credentials: Option<PathBuf>,
    /// `tls/`: this host's certificates (`ca.pem`, `cert.pem`, `key.pem`: the head's
    /// `<run dir>/tls/`, or what `launch certs` issued an actor host).
    #[arg(long)]
    pub certs: Option<PathBuf>,
    /// Zenoh link compression (applies when both ends enable it).
    #[arg(long)]
    pub compression: bool,
    /// Heartbeat id (an actor host's first actor id).
    #[arg(long, default_value_t = 0)]
    pub id: u32,
}

/// Run the bridge until a termination request, its launch's death or (actor side) the loss
/// of the head.
pub fn run(args: Args) -> anyhow::Result<()> {
    let auth = Auth::for_endpoint(
        &args.endpoint,
        args.credentials.as_deref(),
        args.certs.as_deref(),
    )
    .map_err(|e| sscnav_common::exit::ConfigError(format!("bridge: {e:#}")))?;
    crate::bridge::run(&BridgeConfig {
        side: args.side,
        run: args.run,
        prefix: args.prefix,
        endpoint: args.endpoint,
        auth,
        compression: args.compression,
        id: args.id,
    })
}
