//! `polyarm`: launches, supervises and measures the polyarm stack, and starts
//! itself in any node role so that `cargo run --release` needs nothing else built.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod ik_cmd;

#[derive(Debug, Parser)]
#[command(
    name = "polyarm",
    version,
    about = "VSRP control stack for hyper-redundant planar arms"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Solve one target with the polygon or pseudo-inverse IK.
    Ik(ik_cmd::IkArgs),
}

fn main() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Ik(args)) => ik_cmd::run(args),
        None => {
            eprintln!("run: not yet");
            Ok(ExitCode::from(1))
        }
    }
}
