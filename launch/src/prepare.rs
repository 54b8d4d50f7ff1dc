//! What `polyarm run` settles before any process starts: the merged
//! configuration, the task and its checked plan (`polyarm chaos` shares it).

use std::time::Instant;

use anyhow::bail;
use config::StackConfig;
use kinematics::Arm;
use planner::{Plan, TaskSpec};

use crate::args::{IkChoice, RunArgs};
use crate::split_args::link_exe;

/// The merged configuration and task of a run, validated before anything starts.
pub struct Prepared {
    pub config: StackConfig,
    /// The task as every process will load it: with the found stages written
    /// out when the planner searched for them.
    pub task: TaskSpec,
    pub plan: Plan,
    /// Time the planner took to build (and search) the plan, ms.
    pub plan_ms: f64,
}

/// Loads config and task, reconciles the link count, and checks the plan.
///
/// # Errors
/// Any configuration, task or plan error, naming what is wrong.
pub fn prepare(args: &RunArgs) -> anyhow::Result<Prepared> {
    let task = TaskSpec::load(&args.task)?;
    let mut overrides = args.set.clone();
    let explicit_links = args.links.is_some()
        || args
            .set
            .iter()
            .any(|s| s.trim_start().starts_with("links="))
        || args
            .config
            .as_deref()
            .and_then(|p| std::fs::read_to_string(p).ok())
            .and_then(|t| t.parse::<toml::Table>().ok())
            .is_some_and(|t| t.contains_key("links"));
    if let Some(n) = args.links {
        overrides.push(format!("links={n}"));
    }
    if let Some(r) = args.rate {
        overrides.push(format!("rate_hz={r}"));
    }
    if let Some(ns) = &args.namespace {
        // A TOML string; the config's own check refuses a name iceoryx2 cannot use.
        overrides.push(format!("namespace={}", toml::Value::String(ns.clone())));
    }
    match args.ik {
        Some(ik @ IkChoice::BuiltIn(_)) => {
            overrides.push(format!("ik.solver=\"{}\"", ik.name()));
        }
        Some(IkChoice::External) => {
            if !(args.ik_timeout.is_finite() && args.ik_timeout > 0.0) {
                bail!("--ik-timeout {} must be > 0 s", args.ik_timeout);
            }
            // arm_sim waits for the loop to close as long as the launcher
            // waits for the IK, and then some for its start-up.
            if !args
                .set
                .iter()
                .any(|s| s.trim_start().starts_with("startup_timeout_s"))
            {
                overrides.push(format!("startup_timeout_s={}", args.ik_timeout + 10.0));
            }
        }
        None => {}
    }
    if let Some(want) = task.links {
        if !explicit_links {
            overrides.push(format!("links={want}"));
        }
    }
    if let Some(l) = task.link_length {
        overrides.push(format!("link_length={l}"));
    }
    overrides.extend(args.split.overrides(args.config.as_deref())?);
    let config = StackConfig::load(args.config.as_deref(), &overrides)?;
    for warning in &config.warnings {
        eprintln!("polyarm: {warning}");
    }
    if config.link.linked() {
        link_exe()?;
    }
    crate::footprint::check_shm_fits(&config)?;
    let arm = Arm::new(config.links, config.link_length)?;
    if config.ik.solver == config::IkSolver::Nn && args.ik != Some(IkChoice::External) {
        // The IK checks it too; here a bad file stops the run before anything starts.
        ik::NnIk::new(
            &arm,
            ik::Network::for_arm(arm.links(), config.ik.nn_weights.as_deref())?,
        )?;
    }
    let limits = config.velocity_limits();
    let planning = Instant::now();
    let plan = Plan::new(&task, arm, &limits, args.profile)?;
    plan.verify(&limits, 0.002)?;
    let plan_ms = planning.elapsed().as_secs_f64() * 1e3;
    let task = plan.scripted(&task);
    if plan.repeat && args.duration.is_none() {
        bail!(
            "task {} repeats until stopped: give --duration S",
            task.name
        );
    }
    Ok(Prepared {
        config,
        task,
        plan,
        plan_ms,
    })
}
