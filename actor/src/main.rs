use clap::Parser;

fn main() -> anyhow::Result<()> {
    actor::run(actor::Cli::parse())
}
