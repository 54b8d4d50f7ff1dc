//! `ik`: the inverse-kinematics process (polygon or pseudo-inverse).
use clap::Parser;

fn main() -> std::process::ExitCode {
    bus::node::exit_code(ik::node::run(ik::node::Args::parse()))
}
