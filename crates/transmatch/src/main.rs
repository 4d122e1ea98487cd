//! `transmatch`: shape registration in the time of transformers, from the command line.
//! The contract of every subcommand is `docs/cli.md`.
use std::process::ExitCode;

use clap::Parser;

mod cli;
mod commands;
mod device;
mod embedded;
mod failure;

use failure::Failure;

use std::io::Write as _;

fn main() -> ExitCode {
    let cli = match cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { 1 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    init_logging(cli.verbose, cli.quiet);
    tm_spectral::sequential_kernels();
    if let Some(n) = cli.threads {
        if let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n as usize).build_global() {
            eprintln!("error: cannot set {n} threads: {e}");
            return ExitCode::from(2);
        }
    }
    // A panic is our bug, never the input's: report it as an internal error (exit 2). The
    // exception is a message that cannot be printed: stdout or stderr closed by its reader
    // (`2>&1 | head`) ends the command as a closed stdout does (exit 0, the outputs written so far
    // are whole); any other failure to print (a full disk) exits 1. The hook must not print with
    // `eprintln!` itself: a panic inside it aborts the process.
    std::panic::set_hook(Box::new(|info| {
        if print_failure(info.payload()).is_none() {
            let _ = writeln!(std::io::stderr(), "internal error (a bug in transmatch, please report it): {info}");
        }
    }));
    let outcome = std::panic::catch_unwind(|| commands::run(cli)).unwrap_or_else(|payload| match print_failure(payload.as_ref()) {
        Some(message) if message.contains("Broken pipe") => Ok(()),
        Some(message) => Err(Failure::Input(anyhow::anyhow!("{message}"))),
        None => Err(Failure::Internal(anyhow::anyhow!("the command stopped on an internal error"))),
    });
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(e)) => report(&e, 1),
        Err(Failure::Internal(e)) => report(&e, 2),
    }
}

/// The message of a panic that is `print!` / `eprintln!` failing on stdout / stderr.
fn print_failure(payload: &(dyn std::any::Any + Send)) -> Option<&str> {
    let message = payload.downcast_ref::<String>().map(String::as_str).or_else(|| payload.downcast_ref::<&str>().copied());
    message.filter(|m| m.starts_with("failed printing to std"))
}

fn report(e: &anyhow::Error, code: u8) -> ExitCode {
    // A closed stdout (`| head`) is not a failure.
    if e.chain().any(|c| c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)) {
        return ExitCode::SUCCESS;
    }
    let _ = writeln!(std::io::stderr(), "error: {e:#}");
    ExitCode::from(code)
}

/// Status messages (progress lines in logs, training's resuming / validation / checkpoint lines)
/// go through `tracing` to stderr: `info` by default, `-q` warnings only, `-v` debug, `-vv`
/// trace; `RUST_LOG` overrides. Outside a terminal each line carries its time.
fn init_logging(verbose: u8, quiet: bool) {
    use tracing_subscriber::EnvFilter;
    let level = match (quiet, verbose) {
        (true, _) => "warn",
        (false, 0) => "info",
        (false, 1) => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(level));
    let terminal = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).with_ansi(terminal);
    let _ = if terminal { builder.without_time().try_init() } else { builder.try_init() };
}
