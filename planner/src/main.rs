//! `planner`: the task planner process. See `polyarm --help` for the launcher.
use clap::Parser;

fn main() -> std::process::ExitCode {
    bus::node::exit_code(planner::node::run(planner::node::Args::parse()))
}
