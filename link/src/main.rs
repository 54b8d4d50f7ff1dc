//! `polyarm-link`: see the crate doc. `polyarm run --only … --link zenoh`
//! starts it with the half's stack.toml.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = polyarm_link::LinkArgs::parse();
    bus::node::exit_code(polyarm_link::run(args))
}
