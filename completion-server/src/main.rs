use clap::Parser;

fn main() -> anyhow::Result<()> {
    completion_server::run(completion_server::Cli::parse())
}
