//! The `completion-server` process: serves map completion and confidence to the actors
//! over iceoryx2 (`serve`), and the tools around its networks, such as `bench-nets` and
//! `bench-serve`.
//!
//! `main.rs` only parses the command line and calls [`run`], which tests call too.
//!
//! | module | what is inside |
//! |---|---|
//! | [`cli`] | command line, one file per subcommand |
//! | [`evaluation`] | IoU vs nearest fill / no completion, ECE and AUROC vs binary confidence, Fig. 4 |
//! | [`training`] | completion / confidence training: batches, masked losses, checkpoints, curves |
//! | [`prior`] | logit adjustment of a trained completion for the class-mean IoU (`tune-prior`) |
//! | [`class_bias`] | per-class refinement of that adjustment by coordinate ascent (`tune-prior --per-class-rounds`) |
//! | [`netbench`] | timing of the reference networks (stock candle vs fast path) |
//! | [`serve`] | the serving core: batching requests, answering, waking clients, the WaitSet loop |

pub mod class_bias;
pub mod cli;
pub mod evaluation;
pub mod netbench;
pub mod prior;
pub mod segmentation;
pub mod serve;
pub mod training;

pub use cli::{Cli, Command};

/// Run the completion-server CLI.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    sscnav_common::threads::init_logging();
    let _threads = sscnav_common::threads::set_compute_threads(cli.threads);
    cli::dispatch(cli.command)
}
