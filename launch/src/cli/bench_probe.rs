//! `launch bench-probe` (hidden): the echo side of `launch bench`'s transport probe.

use sscnav_common::ipc::RunPrefix;

/// Arguments of `launch bench-probe`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The probe's private iceoryx2 prefix.
    #[arg(long)]
    pub prefix: RunPrefix,
    /// Largest message in bytes.
    #[arg(long)]
    pub bytes: usize,
}

/// Run the echo until the measuring side says stop.
pub fn run(args: Args) -> anyhow::Result<()> {
    crate::signals::install();
    crate::probe::echo(&args.prefix, args.bytes)
}
