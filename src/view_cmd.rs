//! `polyarm view`: the live viewer on a stack that is already running,
//! in this terminal, until the run is done, Ctrl-C, or arm_sim is gone.

use std::ffi::OsString;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

/// `polyarm view --namespace NS [--live ADDR] [--config FILE] [--task TASK]`.
#[derive(Debug, clap::Parser)]
pub struct ViewArgs {
    /// Namespace of the running stack.
    #[arg(long, default_value = "main")]
    pub namespace: String,
    /// Address to serve on (127.0.0.1: this host only; 0.0.0.0:PORT serves others).
    #[arg(long, default_value = live::node::DEFAULT_ADDR)]
    pub live: SocketAddr,
    /// The stack's configuration (the run folder's `stack.toml`): its arm,
    /// d_safe and limits; compiled-in defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The task whose obstacles and inspection points to draw (the run
    /// folder's `task.toml`, or a built-in name); without it, the arm alone.
    #[arg(long)]
    pub task: Option<String>,
    /// Write the viewer's report here (JSON).
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// Serves the namespace live; exit code 0 once it ends cleanly.
pub fn run(args: ViewArgs) -> anyhow::Result<ExitCode> {
    let mut argv: Vec<OsString> = vec![
        "viewer".into(),
        "--namespace".into(),
        args.namespace.clone().into(),
        "--listen".into(),
        args.live.to_string().into(),
    ];
    let optional = [
        ("--config", args.config.map(PathBuf::into_os_string)),
        ("--task", args.task.map(OsString::from)),
        ("--report", args.report.map(PathBuf::into_os_string)),
    ];
    for (flag, value) in optional {
        if let Some(v) = value {
            argv.push(flag.into());
            argv.push(v);
        }
    }
    use clap::Parser;
    let result = live::node::run(live::node::Args::parse_from(argv));
    // The stack may have ended first: the last one out removes the files.
    let _ = bus::Namespace::local(&args.namespace).clean();
    result.map(|()| ExitCode::SUCCESS)
}
