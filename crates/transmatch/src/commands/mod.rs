//! One module per group of subcommands; `run` dispatches.
use crate::cli::{Cli, Command};
use crate::failure::{not_available, CmdResult};

mod bench;
mod convert;
mod data;
mod eval;
mod pictures;
mod model;
mod register;
mod train;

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
        Command::Eval { set, output, method, limit, renders, model } => eval::run(eval::EvalArgs { set: &set, output: &output, method: &method, model: &model, limit, renders, seed }),
        Command::Compare { reports, output, json } => eval::compare(&reports, &output, json),
        Command::Data { action } => data::run(action, seed),
        Command::Train(args) => train::run(args, seed),
        Command::Demo { .. } => not_available("demo", 9),
    }
}
