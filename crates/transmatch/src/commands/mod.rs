//! One module per group of subcommands; `run` dispatches.
use crate::cli::{Cli, Command};
use crate::device::DeviceKind;
use crate::failure::CmdResult;

mod apps;
mod bench;
mod convert;
mod data;
mod demo;
mod eval;
mod model;
mod output;
mod pictures;
mod register;
mod render;
mod train;

/// Runs the parsed command line.
pub fn run(cli: Cli) -> CmdResult {
    let seed = cli.seed.unwrap_or(0);
    let device = cli.device.unwrap_or(DeviceKind::Cpu);
    let mut command = cli.command;
    // The global `--device` reaches every command that runs the network.
    match &mut command {
        Command::Register { model, .. }
        | Command::Match { model, .. }
        | Command::Fit { model, .. }
        | Command::Transfer { model, .. }
        | Command::Interpolate { model, .. }
        | Command::Attention { model, .. }
        | Command::Eval { model, .. }
        | Command::Demo { model, .. } => model.device = device,
        Command::Train(args) => args.device = cli.device,
        _ => {}
    }
    match command {
        Command::Convert { input, output, points, up, ascii } => {
            output::check(&output, &[&input])?;
            convert::run(&input, &output, points, up, ascii)
        }
        Command::Register { source, target, output, model, json } => {
            output::check(&output, &[&source, &target])?;
            register::register(&source, &target, &output, &model, json.json, seed)
        }
        Command::Match { a, b, output, one_way, gt, model, json } => {
            output::check(&output, &[&a, &b])?;
            output::text_only(&output)?;
            register::match_cmd(&a, &b, &output, one_way, gt.as_deref(), &model, json.json, seed)
        }
        Command::Bench { quick, json, only } => bench::run(quick, json, &only, device, seed),
        Command::Fit { scan, output, template, model, json } => {
            output::check(&output, &[&scan])?;
            Ok(apps::fit(&scan, &output, template.as_deref(), &model, json.json, seed)?)
        }
        Command::Transfer { source, target, output, attribute, model } => {
            output::check(&output, &[&source, &target])?;
            Ok(apps::transfer(&source, &target, &output, attribute, &model, seed)?)
        }
        Command::Interpolate { source, t1, t2, steps, output, keep, model } => {
            Ok(apps::interpolate(&source, &t1, &t2, steps, &output, &keep, &model, seed)?)
        }
        Command::Attention { source, target, output, layer, model } => {
            Ok(apps::attention(&source, &target, &output, &layer, &model, seed)?)
        }
        Command::Render { shapes, output, colors_from, reference, errors, views } => {
            Ok(render::run(&shapes, &output, colors_from.as_deref(), reference.as_deref(), errors.as_deref(), &views)?)
        }
        Command::Eval { set, output, method, limit, renders, model, json } => eval::run(eval::EvalArgs {
            set: &set,
            output: &output,
            method: method.into(),
            model: &model,
            limit,
            renders,
            json: json.json,
            seed,
        }),
        Command::Compare { reports, output, json } => eval::compare(&reports, &output, json),
        Command::Data { action } => data::run(action, seed),
        Command::Train(args) => train::run(*args, cli.seed),
        Command::Demo { output, model, json } => Ok(demo::run(&output, &model, json.json, seed)?),
    }
}
