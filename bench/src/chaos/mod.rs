//! `polyarm chaos`: a fault matrix against a real stack. Each trial is one
//! `polyarm run` in a namespace of its own; at a random moment one process is
//! stopped for a while (SIGSTOP, then SIGCONT) or killed (SIGKILL), with or
//! without `--respawn`. The table says what held: completion, limit and
//! clearance violations, the smallest clearance, time to rest, cycles to
//! recover, crashed survivors, files left. `--load` runs busy processes beside
//! every trial's stack, `--lag` gives the simulated arm an actuator lag.
//!
//! [`trial`] runs one trial, [`judge`] says what held in it, [`table`] sums
//! the trials up per process and fault.

use std::path::PathBuf;

use anyhow::{bail, Context};
use config::Role;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde_json::{json, Value};

use launch::timestamp;

mod judge;
mod table;
mod trial;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Fault {
    /// SIGSTOP for a while, then SIGCONT.
    Stall,
    /// SIGKILL; the run stops the arm and ends.
    Kill,
    /// SIGKILL under `polyarm run --respawn`.
    KillRespawn,
}

impl Fault {
    fn name(self) -> &'static str {
        match self {
            Fault::Stall => "stall",
            Fault::Kill => "kill",
            Fault::KillRespawn => "kill+respawn",
        }
    }
}

#[derive(Debug, clap::Parser)]
#[command(name = "polyarm chaos")]
pub struct ChaosArgs {
    /// Task of every trial (built-in name or task file).
    #[arg(long, default_value = "circle")]
    pub task: String,
    /// Links of the arm (default: the task's, else the config's).
    #[arg(long)]
    pub links: Option<usize>,
    /// Task seconds per trial (default: the task's own length; a repeating
    /// task such as the circle needs it).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Trials per process and fault kind (and per stall length given).
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// Processes to hit.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "arm_sim,safety,ik,planner"
    )]
    pub processes: Vec<String>,
    /// Fault kinds.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "stall,kill,kill-respawn"
    )]
    pub faults: Vec<Fault>,
    /// Fixed stall lengths, ms (default: random, log-uniform over 5–1000 ms).
    #[arg(long, value_delimiter = ',')]
    pub stall_ms: Vec<u64>,
    /// Seed of the fault schedule.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stack configuration (TOML) of every trial.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override a config key of every trial (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Parent folder of the chaos folder.
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
    /// Also write the JSON report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Busy processes (`sh -c 'while :; do :; done'`) beside every trial's
    /// stack, for the whole trial; ended by PID when the trial ends.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub load: usize,
    /// Actuator lag of the simulated arm in every trial, seconds (`--set
    /// arm.actuator_lag_s=S`; overrides the config's).
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub lag: f64,
}

/// The config key `--lag` sets.
const LAG_KEY: &str = "arm.actuator_lag_s";

/// One trial's plan.
struct Trial {
    process: String,
    fault: Fault,
    stall_ms: u64,
    /// When the fault comes, as a fraction of the task's duration after the loop closed.
    at_fraction: f64,
}

pub fn run(args: ChaosArgs) -> anyhow::Result<std::process::ExitCode> {
    check_args(&args)?;
    let duration = task_seconds(&args)?;
    let trials = plan_trials(&args);
    let dir = args.out.join(format!("chaos-{}", timestamp()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    eprintln!(
        "polyarm chaos: {} trials of {} ({} s each, load {}, lag {} s) into {}",
        trials.len(),
        args.task,
        duration,
        args.load,
        args.lag,
        dir.display()
    );
    let mut results = Vec::new();
    for (i, t) in trials.iter().enumerate() {
        if launch::interrupted() {
            break;
        }
        let r = trial::run_trial(&args, duration, t, i, &dir)?;
        eprintln!(
            "  [{}/{}] {} {}{}: {}",
            i + 1,
            trials.len(),
            t.fault.name(),
            t.process,
            if t.fault == Fault::Stall {
                format!(" {} ms", t.stall_ms)
            } else {
                String::new()
            },
            r["verdict"].as_str().unwrap_or("?")
        );
        results.push(r);
    }
    report(&args, duration, results, &dir)
}

/// Refuses processes that are not roles, a bad lag, and a lag given by `--set`.
fn check_args(args: &ChaosArgs) -> anyhow::Result<()> {
    for p in &args.processes {
        if Role::from_name(p).is_none() {
            bail!("--processes: '{p}' is not one of {}", Role::names(", "));
        }
    }
    if !(args.lag.is_finite() && args.lag >= 0.0) {
        bail!(
            "--lag must be a finite number of seconds >= 0, not {}",
            args.lag
        );
    }
    if args
        .set
        .iter()
        .any(|s| s.split_once('=').is_some_and(|(k, _)| k.trim() == LAG_KEY))
    {
        bail!("--set {LAG_KEY}: give the lag as --lag (the report records it)");
    }
    Ok(())
}

/// Every trial of the matrix, its stall length and moment drawn from the seed.
fn plan_trials(args: &ChaosArgs) -> Vec<Trial> {
    let mut rng = StdRng::seed_from_u64(args.seed);
    let mut trials = Vec::new();
    for process in &args.processes {
        for &fault in &args.faults {
            let lengths: Vec<Option<u64>> = if fault == Fault::Stall && !args.stall_ms.is_empty() {
                args.stall_ms.iter().map(|&m| Some(m)).collect()
            } else {
                vec![None]
            };
            for fixed in lengths {
                for _ in 0..args.trials {
                    // Log-uniform: as many short stalls as long ones.
                    let random_ms = (5f64.ln() + rng.random::<f64>() * (1000f64 / 5.0).ln()).exp();
                    trials.push(Trial {
                        process: process.clone(),
                        fault,
                        stall_ms: fixed.unwrap_or(random_ms.round() as u64),
                        at_fraction: 0.1 + 0.6 * rng.random::<f64>(),
                    });
                }
            }
        }
    }
    trials
}

/// The table and every trial, written (`chaos.json`, `chaos.md`) and
/// printed; exit code 0 if every cell met its targets.
fn report(
    args: &ChaosArgs,
    duration: f64,
    results: Vec<Value>,
    dir: &std::path::Path,
) -> anyhow::Result<std::process::ExitCode> {
    let table = table::aggregate(&results);
    let report = json!({
        "task": args.task,
        "duration_s": duration,
        "trials_per_cell": args.trials,
        "seed": args.seed,
        "load": args.load,
        "lag_s": args.lag,
        "table": table,
        "trials": results,
    });
    let text = serde_json::to_string_pretty(&report)?;
    std::fs::write(dir.join("chaos.json"), &text)?;
    if let Some(p) = &args.json {
        std::fs::write(p, &text).with_context(|| format!("writing {}", p.display()))?;
    }
    let md = table::markdown(&report);
    std::fs::write(dir.join("chaos.md"), &md)?;
    print!("{md}");
    eprintln!("polyarm chaos: report in {}", dir.display());
    let all_met = table
        .as_array()
        .is_some_and(|rows| rows.iter().all(|r| r["targets_met"] == true));
    Ok(if all_met {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    })
}

/// Task seconds of one trial: `--duration`, else the plan's length, found the
/// way `polyarm run` finds it (the same config, links and task).
fn task_seconds(args: &ChaosArgs) -> anyhow::Result<f64> {
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration must be > 0");
        }
        return Ok(d);
    }
    let prepared = launch::prepare(&launch::RunArgs {
        config: args.config.clone(),
        task: args.task.clone(),
        links: args.links,
        set: trial_sets(args),
        ..<launch::RunArgs as clap::Parser>::parse_from(["polyarm run"])
    })?;
    Ok(prepared.plan.duration_s())
}

/// The `--set`s of every trial: the user's, then the lag (`{:?}` keeps a
/// TOML float: `0.0`, not the integer `0`).
fn trial_sets(args: &ChaosArgs) -> Vec<String> {
    let mut sets = args.set.clone();
    sets.push(format!("{LAG_KEY}={:?}", args.lag));
    sets
}
