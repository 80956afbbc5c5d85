use clap::Parser;
use std::process::ExitCode;

/// A configuration error (launch's own, or a child's that ended the run) exits with
/// `sscnav_common::exit::CONFIG_ERROR` (78); any other error with 1.
fn main() -> ExitCode {
    match launch::run(launch::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            sscnav_common::exit::exit_code_for(&*e)
        }
    }
}
