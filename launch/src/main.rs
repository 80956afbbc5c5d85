use clap::Parser;

fn main() -> anyhow::Result<()> {
    launch::run(launch::Cli::parse())
}
