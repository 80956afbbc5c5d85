use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    match launch::run(launch::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
