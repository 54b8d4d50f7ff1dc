//! `polyarm`: launches, supervises and measures the polyarm stack, and starts
//! itself in any node role so that `cargo run --release` needs nothing else built.

use std::ffi::OsString;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

mod clean_cmd;
mod ik_cmd;
mod record_cmd;
mod replay_cmd;
mod replay_live;
mod search_cmd;
mod top_cmd;
mod view_cmd;

#[derive(Debug, Parser)]
#[command(
    name = "polyarm",
    version,
    about = "VSRP control stack for hyper-redundant planar arms"
)]
struct Cli {
    /// Print the compiled-in stack configuration (TOML) and exit.
    #[arg(long)]
    show_default_config: bool,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the four-process stack on a task (the default command).
    Run(launch::RunArgs),
    /// Latency of the stack against a copy-forward floor pipeline, per rate, n, IK and wait strategy.
    Bench(bench::latency::BenchArgs),
    /// Fault matrix: stall (SIGSTOP/SIGCONT) or kill each process of a running stack at random moments.
    Chaos(bench::chaos::ChaosArgs),
    /// Record every message of a running stack into an MCAP file.
    Record(record_cmd::RecordArgs),
    /// Export a recording (`run.mcap`) as CSV.
    Export(record_cmd::ExportArgs),
    /// Feed a recording's setpoints through another IK and the safety filter, offline, and compare.
    Replay(replay_cmd::ReplayArgs),
    /// Live view of a running stack: rates, CPU, per-hop latency, QP-active, stale and lost cycles.
    Top(top_cmd::TopArgs),
    /// Serve a running stack live to Foxglove over WebSocket (3D scene and plots, docs/live.md).
    View(view_cmd::ViewArgs),
    /// Solve one target with the polygon, network or pseudo-inverse IK.
    Ik(ik_cmd::IkArgs),
    /// The planner's stage search alone, with its cost (`--compare`: against the arc-first search).
    Search(search_cmd::SearchArgs),
    /// Measure the paper's claims for its network against the exact inverse and the pseudo-inverse.
    Claims(bench::claims::ClaimsArgs),
    /// Remove what a finished (or killed) stack left in /dev/shm and /tmp/iceoryx2.
    Clean {
        /// Namespace of the stack.
        #[arg(long, default_value = "main")]
        namespace: String,
    },
    /// One end of the bench's raw two-hop ring (started by `polyarm bench`).
    #[command(hide = true)]
    Ring(bench::ring::RingArgs),
    /// Run one process of the stack in this terminal (same as its own binary).
    Node {
        role: Role,
        /// The process's own arguments (see `polyarm node <role> --help`).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<OsString>,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
#[value(rename_all = "snake_case")]
enum Role {
    Planner,
    Ik,
    Safety,
    ArmSim,
    Recorder,
    Viewer,
}

fn node(role: Role, args: Vec<OsString>) -> ExitCode {
    let argv = |name: &str| std::iter::once(OsString::from(name)).chain(args.clone());
    let result = match role {
        Role::Planner => planner::node::run(planner::node::Args::parse_from(argv("planner"))),
        Role::Ik => ik::node::run(ik::node::Args::parse_from(argv("ik"))),
        Role::Safety => safety::node::run(safety::node::Args::parse_from(argv("safety"))),
        Role::ArmSim => arm_sim::node::run(arm_sim::node::Args::parse_from(argv("arm_sim"))),
        Role::Recorder => record::node::run(record::node::Args::parse_from(argv("recorder"))),
        Role::Viewer => live::node::run(live::node::Args::parse_from(argv("viewer"))),
    };
    bus::node::exit_code(result)
}

/// An error ends the command with one line on stderr (its causes joined by
/// `: `) and exit code 1; a run that is not ok has its own codes (see `run`).
fn main() -> ExitCode {
    match command() {
        Ok(code) => code,
        Err(e) => {
            let chain: Vec<String> = e.chain().map(ToString::to_string).collect();
            eprintln!("error: {}", chain.join(": "));
            ExitCode::FAILURE
        }
    }
}

fn command() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    if cli.show_default_config {
        print!("{}", config::StackConfig::default().to_toml());
        return Ok(ExitCode::SUCCESS);
    }
    match cli.command {
        Some(Command::Ik(args)) => ik_cmd::run(args),
        Some(Command::Claims(args)) => bench::claims::run(args),
        Some(Command::Search(args)) => search_cmd::run(args),
        Some(Command::Bench(args)) => bench::latency::run(args),
        Some(Command::Chaos(args)) => bench::chaos::run(args),
        Some(Command::Node { role, args }) => Ok(node(role, args)),
        Some(Command::Ring(args)) => bench::ring::run(args),
        Some(Command::Run(args)) => launch::run(args),
        Some(Command::Record(args)) => record_cmd::record(args),
        Some(Command::Export(args)) => record_cmd::export(args),
        Some(Command::Replay(args)) => replay_cmd::run(args),
        Some(Command::Top(args)) => top_cmd::run(args),
        Some(Command::View(args)) => view_cmd::run(args),
        Some(Command::Clean { namespace }) => clean_cmd::run(&namespace),
        None => launch::run(launch::RunArgs::parse_from(["polyarm run"])),
    }
}
