use clap::Parser;

fn main() -> anyhow::Result<()> {
    learner::run(learner::Cli::parse())
}
