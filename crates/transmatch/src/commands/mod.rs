//! One module per group of subcommands; `run` dispatches.
use crate::cli::{Cli, Command};
use crate::failure::{not_available, CmdResult};

mod bench;
mod convert;
mod data;
mod model;
mod register;

/// Runs the parsed command line.
pub fn run(cli: Cli) -> CmdResult {
    let seed = cli.seed;
    match cli.command {
        Command::Convert { input, output, points, up, ascii } => convert::run(&input, &output, points, up, ascii),
        Command::Register { source, target, output, model } => register::register(&source, &target, &output, &model, seed),
        Command::Match { a, b, output, one_way, model } => register::match_cmd(&a, &b, &output, one_way, &model, seed),
        Command::Bench { quick, json, only, device } => bench::run(quick, json, &only, device, seed),
        Command::Fit { .. } => not_available("fit", 6),
        Command::Transfer { .. } => not_available("transfer", 6),
        Command::Interpolate { .. } => not_available("interpolate", 6),
        Command::Attention { .. } => not_available("attention", 6),
        Command::Render { .. } => not_available("render", 7),
        Command::Eval { .. } => not_available("eval", 7),
        Command::Data { action } => data::run(action, seed),
        Command::Train { .. } => not_available("train", 5),
        Command::Demo { .. } => not_available("demo", 9),
    }
}
