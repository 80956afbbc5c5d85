//! `actor houses …`: generate, inspect and export houses.

use clap::Subcommand;

/// Arguments of `actor houses`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to do with houses.
    #[command(subcommand)]
    pub command: HousesCommand,
}

/// `actor houses` subcommands.
#[derive(Debug, Subcommand)]
pub enum HousesCommand {
    /// Print the summary of one generated house.
    Show {
        /// House seed.
        #[arg(long)]
        seed: u64,
    },
}

/// Run `actor houses`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        HousesCommand::Show { seed } => {
            anyhow::bail!("house generation for seed {seed} is not built yet")
        }
    }
}
