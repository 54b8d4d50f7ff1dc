//! `polyarm run` in four steps: [`prepare`](crate::prepare()) the run,
//! [`start`](crate::start) its processes (the recorder first),
//! [`supervise`](crate::supervisor) them, and [`collect`](crate::collect)
//! what they report into the summary.

use std::process::ExitCode;
use std::time::Duration;

use crate::args::{IkChoice, RunArgs};
use crate::folder::RunFiles;
use crate::prepare::{prepare, Prepared};
use crate::start::{announce, start};
use crate::supervisor::Rules;

/// Runs the stack; exit code 0 if the summary says ok, 1 otherwise, 2 on bad input.
pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let prepared = match prepare(&args) {
        Ok(p) => p,
        Err(e) => return Ok(refuse(&args, &e)),
    };
    let files = RunFiles::create(&args, &prepared)?;
    crate::interrupt::install();
    let (supervisor, launched) = start(&args, &prepared, &files)?;
    if !args.json && !args.quiet {
        announce(&prepared, &files, launched.ik_name);
    }
    let supervised = supervisor.supervise(&rules(&args, &prepared))?;
    crate::collect::collect(&args, &prepared, &files, launched, supervised)
}

/// A run that cannot start: its reason on stderr (and in `--summary`, where
/// the bench reads why a combination could not run), exit code 2.
fn refuse(args: &RunArgs, e: &anyhow::Error) -> ExitCode {
    let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
    eprintln!("error: {}", chain.join(": "));
    if let Some(path) = &args.summary {
        let _ = std::fs::write(
            path,
            serde_json::json!({"ok": false, "problems": [chain.join(": ")]}).to_string(),
        );
    }
    ExitCode::from(2)
}

/// The run's bounds: the planned duration allowed 1.5× and some, and the
/// time arm_sim may take to brake to rest.
fn rules(args: &RunArgs, prepared: &Prepared) -> Rules {
    let config = &prepared.config;
    let planned = args.duration.unwrap_or(prepared.plan.duration_s());
    // Task time runs slower than wall time when the machine stalls arm_sim (its
    // missed ticks are not simulated: 9 % on the 2-core VM) or the arm brakes,
    // so allow 1.5× and some.
    let limit = Duration::from_secs_f64(1.5 * planned + config.startup_timeout_s + 30.0);
    let vmax = config.velocity_limits();
    let amax = config.acceleration_limits();
    let rest_bound_s = vmax
        .iter()
        .zip(&amax)
        .map(|(v, a)| v / a)
        .fold(0.0, f64::max)
        + f64::from(config.deadline_cycles()) * config.period_s();
    Rules {
        limit,
        rest_bound_s,
        sample_every: args.sample_every,
        external_ik_timeout: (args.ik == Some(IkChoice::External)).then_some(args.ik_timeout),
        namespace: bus::Namespace::of(config),
        quiet: args.quiet,
    }
}
