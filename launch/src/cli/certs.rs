//! `launch certs RUN_DIR --host NAME --out DIR`: issue an actor host its client certificate
//! of a run's own certificate authority (made in `RUN_DIR/tls/` by the run's `launch train
//! --listen tls/HOST:PORT`), for `launch actors --connect tls/… --certs DIR` there.

use std::path::PathBuf;

use crate::rundir::RunDir;

/// Arguments of `launch certs`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The head's run directory (its `tls/` holds the run's authority).
    pub run_dir: PathBuf,
    /// The actor host's name (the certificate's subject; for the logs of the head).
    #[arg(long)]
    pub host: String,
    /// Where to write `ca.pem`, `cert.pem` and `key.pem` (mode 0600; copy the directory to
    /// the actor host, and keep `key.pem` secret).
    #[arg(long)]
    pub out: PathBuf,
    /// Days the certificate is valid.
    #[arg(long, default_value_t = 365)]
    pub days: i64,
}

/// Run `launch certs`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let dir = RunDir::new(args.run_dir.clone());
    let files = crate::bridge::tls::issue_host(&dir.tls(), &args.host, args.days, &args.out)?;
    println!(
        "issued {} a certificate of run {}'s authority, valid {} days: {} (with {} and {}); copy {} to that host and run `launch actors RUNFILE --connect tls/HEAD:PORT --certs DIR --first-id K` there",
        args.host,
        args.run_dir.display(),
        args.days,
        files.cert.display(),
        files.ca.display(),
        files.key.display(),
        args.out.display()
    );
    Ok(())
}
