//! One module per subcommand, each with its `Args` and its `run`; [`run`] dispatches.
use crate::cli::{Cli, Command};
use crate::failure::CmdResult;

pub mod adapt;
pub mod attention;
pub mod baseline;
pub mod batch;
pub mod bench;
pub mod compare;
pub mod convert;
pub mod data;
pub mod demo;
pub mod eval;
pub mod fit;
pub mod interpolate;
pub mod matching;
pub mod model;
pub mod output;
mod pictures;
pub mod progress;
pub mod register;
pub mod render;
mod report_page;
pub mod shard;
pub mod train;
pub mod transfer;
pub mod zoomout;

/// `transmatch completions SHELL`: the shell's completion script on stdout.
#[derive(clap::Args, Debug)]
pub struct CompletionsArgs {
    /// bash, zsh, fish, elvish or powershell.
    pub shell: clap_complete::Shell,
}

fn completions(args: CompletionsArgs) -> CmdResult {
    let mut command = <Cli as clap::CommandFactory>::command();
    clap_complete::generate(args.shell, &mut command, "transmatch", &mut std::io::stdout());
    Ok(())
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> CmdResult {
    let g = &cli.globals;
    match cli.command {
        Command::Convert(a) => convert::run(a),
        Command::Register(a) => register::run(a, g),
        Command::Match(a) => matching::run(a, g),
        Command::Fit(a) => fit::run(a, g),
        Command::Transfer(a) => transfer::run(a, g),
        Command::Interpolate(a) => interpolate::run(a, g),
        Command::Attention(a) => attention::run(a, g),
        Command::Render(a) => render::run(a),
        Command::Eval(a) => eval::run(a, g),
        Command::Compare(a) => compare::run(a),
        Command::Data(a) => data::run(a, g),
        Command::Train(a) => train::run(*a, g),
        Command::Adapt(a) => adapt::run(*a, g),
        Command::Baseline(a) => baseline::run(a, g),
        Command::Demo(a) => demo::run(a, g),
        Command::Bench(a) => bench::run(a, g),
        Command::Batch(a) => batch::run(a, g),
        Command::Completions(a) => completions(a),
    }
}
