//! `safety`: the QP safety filter process.
use clap::Parser;

fn main() -> std::process::ExitCode {
    bus::node::exit_code(safety::node::run(safety::node::Args::parse()))
}
