use clap::Parser;
use std::process::ExitCode;

/// Errors print as `anyhow` prints them; a configuration error exits with
/// `sscnav_common::exit::CONFIG_ERROR` (78), which `launch` does not restart.
fn main() -> ExitCode {
    match actor::run(actor::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:?}");
            sscnav_common::exit::exit_code_for(&*e)
        }
    }
}
