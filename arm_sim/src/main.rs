//! `arm_sim`: the simulated arm and clock process.
use clap::Parser;

fn main() -> std::process::ExitCode {
    bus::node::exit_code(arm_sim::node::run(arm_sim::node::Args::parse()))
}
