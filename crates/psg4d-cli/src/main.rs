//! `psg4d`: the command-line program of the psg4d toolkit. One subcommand
//! per job; all behaviour lives in the library crates. This binary parses
//! arguments (`args`), dispatches to one module per command (`cmd/`),
//! draws progress bars (`progress`) and prints.

use clap::Parser;
use std::process::ExitCode;

mod args;
mod cmd;
mod datasets;
mod drive;
mod outputs;
mod progress;
mod rrd;

use args::{BenchCommand, Cli, Command, EvalCommand, PrepareCommand, TrainCommand};

fn main() -> ExitCode {
    psg4d_model::kernels::retain_freed_memory();
    // Output cut short (`psg4d info … | head`) ends the program quietly, as
    // Unix tools do, instead of a panic on a broken pipe.
    // SAFETY: restoring the default disposition of SIGPIPE before any
    // thread starts has no other effect.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("PSG4D_LOG")
                .unwrap_or_else(|_| "warn,rustdds=off".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let result = match Cli::parse().command {
        Command::Info(a) => cmd::info::run(a),
        Command::Validate(a) => cmd::validate::run(a),
        Command::Convert(a) => cmd::convert::run(a),
        Command::ExampleData(a) => cmd::convert::example(a),
        Command::Doctor(a) => cmd::doctor::run(a),
        Command::Prepare {
            what: PrepareCommand::Hoi(a),
        } => cmd::doctor::prepare(a),
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Points(a) => cmd::points::run(a),
        Command::Agent(a) => cmd::agent::run(a),
        Command::Viz(a) => cmd::viz::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Segment(a) => cmd::segment::run(a),
        Command::Infer(a) => cmd::infer::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::Train { what } => match what {
            TrainCommand::Seg(a) => cmd::train::seg(a),
            TrainCommand::Rel(a) => cmd::train::rel(&a),
            TrainCommand::Pipeline(a) => cmd::train::pipeline(a),
        },
        Command::Bench {
            what: BenchCommand::Table(a),
        } => cmd::bench::table(a),
        Command::Bench {
            what: BenchCommand::Suite(a),
        } => cmd::bench::suite(a),
        Command::Bench {
            what: BenchCommand::Read(a),
        } => cmd::bench::read(a),
        Command::Bench {
            what: BenchCommand::Robot(a),
        } => cmd::robot::run(a),
        Command::Eval {
            merge: Some(EvalCommand::Merge { parts, json }),
            ..
        } => cmd::eval::merge(&parts, json.as_deref()),
        Command::Eval { merge: None, args } => cmd::eval::run(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
