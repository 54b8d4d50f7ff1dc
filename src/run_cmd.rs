//! `polyarm run`: start the four processes, supervise them, merge their reports.

use std::path::{Path, PathBuf};
use std::process::{Child, ExitCode};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use config::StackConfig;
use kinematics::Arm;
use planner::{Plan, ProfileName, TaskSpec};
use serde_json::Value;

use crate::split_args::{link_exe, SplitArgs};
use crate::supervisor::{describe, last_error_line, write_pids, LinkStop, OrderedStop, Spawner};

/// Default task of `polyarm run` and of `cargo run --release`.
pub const DEFAULT_TASK: &str = "bottle";

#[derive(Debug, clap::Parser)]
#[command(name = "polyarm run")]
pub struct RunArgs {
    /// Stack configuration (TOML); compiled-in defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Built-in task (bottle, point, circle, structure-change, line-first, point-floor) or a task file.
    #[arg(long, default_value = DEFAULT_TASK)]
    pub task: String,
    /// IK process to run (overrides `ik.solver`); `external` starts every
    /// process but the IK and waits for one of your own to connect (a node
    /// named `ik` in the namespace, see docs/protocol.md).
    #[arg(long, value_enum)]
    pub ik: Option<IkChoice>,
    /// With `--ik external`: seconds to wait for the external IK to connect.
    #[arg(long, default_value_t = 60.0)]
    pub ik_timeout: f64,
    /// Number of links (a task written for another n is refused).
    #[arg(long)]
    pub links: Option<usize>,
    /// Control rate, Hz.
    #[arg(long)]
    pub rate: Option<f64>,
    /// The stack's iceoryx2 namespace (overrides `namespace`): stacks in
    /// different namespaces do not see each other.
    #[arg(long)]
    pub namespace: Option<String>,
    /// Stop after this many seconds of task time.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Time profile of every stage.
    #[arg(long, value_enum)]
    pub profile: Option<ProfileName>,
    /// Override a config key, e.g. `--set limits.joint_velocity=1.0` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Also write the JSON summary here.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Parent folder of the run folder.
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
    /// Print the summary as JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Skip the figures (PNG, GIF); `run.mcap` is still written.
    #[arg(long)]
    pub no_figures: bool,
    /// Do not record: no `run.mcap`, and so no figures.
    #[arg(long)]
    pub no_record: bool,
    /// Seconds between endurance samples (VmRSS per process, /dev/shm files).
    #[arg(long, default_value_t = 60.0)]
    pub sample_every: f64,
    /// Restart a planner, IK or safety that dies, up to 3 times each; the
    /// task resumes from where the arm braked. A dead arm_sim ends the run.
    #[arg(long)]
    pub respawn: bool,
    /// One half of a stack split over two hosts (`--only`, `--link`, …).
    #[command(flatten)]
    pub split: SplitArgs,
    /// Print nothing (for `polyarm bench`, which reads `--summary`).
    #[arg(skip)]
    pub quiet: bool,
    /// The copy-forward floor pipeline. Only `polyarm bench` sets it: no
    /// config key or command-line flag of `polyarm run` reaches it.
    #[arg(skip)]
    pub floor: bool,
}

/// The IK `polyarm run` starts: a built-in one, or none (`external`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum IkChoice {
    Polygon,
    Pinv,
    /// The paper's neural network (the built-in weights for n, or `ik.nn_weights`).
    Nn,
    /// Start every process but the IK; wait for one started by hand.
    External,
}

impl IkChoice {
    pub fn name(self) -> &'static str {
        match self {
            IkChoice::Polygon => "polygon",
            IkChoice::Pinv => "pinv",
            IkChoice::Nn => "nn",
            IkChoice::External => "external",
        }
    }
}

impl From<config::IkSolver> for IkChoice {
    fn from(k: config::IkSolver) -> Self {
        match k {
            config::IkSolver::Polygon => IkChoice::Polygon,
            config::IkSolver::Pinv => IkChoice::Pinv,
            config::IkSolver::Nn => IkChoice::Nn,
        }
    }
}

/// Respawns of one role under `--respawn`.
pub const MAX_RESPAWNS: u32 = 3;

/// True once Ctrl-C (or SIGTERM) reached the launcher.
pub fn interrupted() -> bool {
    STOP.load(Ordering::SeqCst)
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

use config::Role;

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
        Some(ik @ (IkChoice::Polygon | IkChoice::Pinv | IkChoice::Nn)) => {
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

fn statuses_all_running(statuses: &[Option<std::process::ExitStatus>]) -> bool {
    statuses.iter().all(Option::is_none)
}

pub fn timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm), UTC.
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

fn read_json(path: &Path) -> Value {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null)
}

/// Runs the stack; exit code 0 if the summary says ok, 1 otherwise, 2 on bad input.
pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let prepared = match prepare(&args) {
        Ok(p) => p,
        Err(e) => {
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", chain.join(": "));
            if let Some(path) = &args.summary {
                // The bench reads why a combination could not run.
                let _ = std::fs::write(
                    path,
                    serde_json::json!({"ok": false, "problems": [chain.join(": ")]}).to_string(),
                );
            }
            return Ok(ExitCode::from(2));
        }
    };
    let Prepared {
        config,
        task,
        plan,
        plan_ms,
    } = prepared;
    // A half's folder names its roles: two halves on one machine never share one.
    let half = if config.link.linked() {
        format!("-{}", role_names(&config.link.roles, "+"))
    } else {
        String::new()
    };
    let run_dir = args
        .out
        .join(format!("{}-{}{half}", task.name, timestamp()));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let config_path = run_dir.join("stack.toml");
    std::fs::write(&config_path, config.to_toml())?;
    let task_path = run_dir.join("task.toml");
    std::fs::write(&task_path, toml::to_string(&task)?)?;

    // SAFETY: the handler only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
    let exe = std::env::current_exe().context("locating the polyarm binary")?;
    let launch_ns = bus::time::now_ns();
    let started = Instant::now();
    let spawner = Spawner {
        exe,
        run_dir: run_dir.clone(),
        config_path: config_path.clone(),
        task_path: task_path.clone(),
        launch_ns,
        profile: args.profile,
        duration: args.duration,
        floor: args.floor,
    };
    let external_ik = args.ik == Some(IkChoice::External);
    let ik_name = if external_ik {
        "external"
    } else {
        config.ik.solver.name()
    };
    // The recorder first, so that it taps every topic before the loop closes.
    let recording = (!args.no_record && !args.floor).then(|| run_dir.join("run.mcap"));
    let mut recorder = match &recording {
        Some(path) => Some(crate::record_cmd::start_recorder(
            &spawner.exe,
            &run_dir,
            &config_path,
            &[config_path.clone(), task_path.clone()],
            path,
        )?),
        None => None,
    };
    let namespace = bus::Namespace::of(&config);
    let mut children: Vec<(&str, Child)> = Vec::new();
    let mut pgid: i32 = 0;
    let here = Role::ALL
        .into_iter()
        .filter(|r| config.link.runs(*r) && !(external_ik && *r == Role::Ik))
        .map(Role::name);
    for role in here {
        let child = spawner.spawn(role, pgid, 0)?;
        if pgid == 0 {
            pgid = child.id() as i32;
        }
        children.push((role, child));
    }
    if config.link.linked() {
        // After the stages: it relays between the services they opened.
        let child = spawner.spawn_link(&link_exe()?, pgid)?;
        if pgid == 0 {
            pgid = child.id() as i32;
        }
        children.push((bus::half::LINK_ROLE, child));
    }
    let roles_here: Vec<String> = children.iter().map(|(r, _)| r.to_string()).collect();
    let clock_index = children.iter().position(|(r, _)| *r == "arm_sim");
    let mut link_stop = LinkStop::new(&children);
    write_pids(&run_dir, &children)?;
    if !args.json && !args.quiet {
        if let Some(found) = &plan.search {
            eprintln!(
                "polyarm: planner found {} stages for {} in {plan_ms:.0} ms ({} motions checked, {} configurations queued, clearance ≥ {:.3} m); they are in {}",
                found.stages,
                task.name,
                found.checked,
                found.queued,
                found.min_clearance_m,
                task_path.display()
            );
        }
        eprintln!(
            "polyarm: {} on {} links at {} Hz with the {} IK, namespace '{}', run folder {}",
            task.name,
            config.links,
            config.rate_hz,
            ik_name,
            config.namespace,
            run_dir.display()
        );
        if config.link.linked() {
            eprintln!(
                "polyarm: this half runs {}; the other half is reached over Zenoh ({})",
                role_names(&config.link.roles, ", "),
                config
                    .link
                    .listen
                    .iter()
                    .map(|e| format!("listening on {e}"))
                    .chain(
                        config
                            .link
                            .connect
                            .iter()
                            .map(|e| format!("connecting to {e}"))
                    )
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        if let Some(domain) = &config.link.domain {
            eprintln!("polyarm: iceoryx2 domain '{domain}' (files iox2_{domain}_…)");
        }
        eprintln!(
            "polyarm: scheduling: {}",
            bus::sched::realtime_choice(&config).line
        );
    }

    // Supervise. A dying planner, IK or safety is respawned (--respawn) or the
    // run is stopped in order: arm_sim first, which brakes the arm to rest
    // within its limits and exits, then the others. A dead arm_sim ends the
    // run; the others notice its node is gone and exit on their own.
    let planned = args.duration.unwrap_or(plan.duration_s());
    // Task time runs slower than wall time when the machine stalls arm_sim (its
    // missed ticks are not simulated: 9 % on the 2-core VM) or the arm brakes,
    // so allow 1.5× and some.
    let limit = Duration::from_secs_f64(1.5 * planned + config.startup_timeout_s + 30.0);
    let mut statuses: Vec<Option<std::process::ExitStatus>> = vec![None; children.len()];
    let mut failure: Option<String> = None;
    let mut faults: Vec<Value> = Vec::new();
    let mut respawns: std::collections::BTreeMap<&str, u32> = Default::default();
    let mut stop: Option<OrderedStop> = None;
    let mut footprint = crate::footprint::Footprint::default();
    let mut roles_pids: Vec<(&str, u32)> = children.iter().map(|(r, c)| (*r, c.id())).collect();
    let mut last_sample = Instant::now();
    let every = Duration::from_secs_f64(args.sample_every.max(0.1));
    let mut next_endurance = started + every;
    let vmax = config.velocity_limits();
    let amax = config.acceleration_limits();
    let rest_bound_s = vmax
        .iter()
        .zip(&amax)
        .map(|(v, a)| v / a)
        .fold(0.0, f64::max)
        + f64::from(config.deadline_cycles()) * config.period_s();
    // With --ik external: until a node `ik` shows up in the namespace.
    let mut awaiting_ik = external_ik.then(|| started + Duration::from_secs_f64(args.ik_timeout));
    if external_ik && !args.quiet {
        eprintln!(
            "polyarm: waiting up to {:.0} s for an external IK (a node named 'ik' in namespace '{}'), e.g. the Python one (examples/python-ik/README.md):\n  target/python-ik-venv/bin/python examples/python-ik/ik.py --namespace {}",
            args.ik_timeout, config.namespace, config.namespace
        );
    }
    loop {
        if let Some(deadline) = awaiting_ik {
            if namespace.find_node(Role::Ik.name()) == Some(true) {
                awaiting_ik = None;
                if !args.quiet {
                    eprintln!("polyarm: external IK connected");
                }
            } else if Instant::now() > deadline && failure.is_none() {
                failure = Some(format!(
                    "no external IK connected within {:.0} s (no node 'ik' in namespace '{}')",
                    args.ik_timeout, config.namespace
                ));
            }
        }
        if Instant::now() >= next_endurance && statuses_all_running(&statuses) {
            footprint.sample_endurance(&roles_pids, &namespace, started.elapsed().as_secs_f64());
            next_endurance += every;
        }
        // Every 100 ms: peak RSS and the namespace's shared-memory files.
        if last_sample.elapsed() >= Duration::from_millis(100) {
            footprint.sample(&roles_pids, &namespace);
            last_sample = Instant::now();
        }
        for i in 0..children.len() {
            if statuses[i].is_some() {
                continue;
            }
            let role = children[i].0;
            let Ok(Some(status)) = children[i].1.try_wait() else {
                continue;
            };
            statuses[i] = Some(status);
            let stopping = stop.is_some();
            if status.success() || stopping {
                continue;
            }
            let why = last_error_line(&run_dir.join(format!("{role}.log")))
                .map(|l| format!(": {l}"))
                .unwrap_or_default();
            let at_s = started.elapsed().as_secs_f64();
            let count = respawns.entry(role).or_insert(0);
            // On a half without the clock, the clock is the other half's.
            let clock_alive = clock_index.is_none_or(|c| statuses[c].is_none());
            let respawn = args.respawn
                && role != "arm_sim"
                && role != bus::half::LINK_ROLE
                && *count < MAX_RESPAWNS
                && clock_alive;
            faults.push(serde_json::json!({
                "process": role,
                "status": describe(status),
                "at_s": at_s,
                "at_ns": bus::time::now_ns(),
                "respawned": respawn,
            }));
            if respawn {
                *count += 1;
                eprintln!(
                    "polyarm: {role} {}{why}: respawning ({} of {MAX_RESPAWNS})",
                    describe(status),
                    *count
                );
                match spawner.spawn(role, pgid, *count) {
                    Ok(child) => {
                        roles_pids[i] = (role, child.id());
                        children[i].1 = child;
                        statuses[i] = None;
                        write_pids(&run_dir, &children)?;
                    }
                    Err(e) => {
                        failure.get_or_insert(format!("{role} could not be respawned: {e:#}"));
                    }
                }
                continue;
            }
            failure.get_or_insert(format!("{role} {}{why}", describe(status)));
        }
        if statuses.iter().all(Option::is_some) {
            break;
        }
        if let Some(l) = &mut link_stop {
            l.advance(&children, &statuses);
        }
        let interrupted = STOP.load(Ordering::SeqCst);
        if stop.is_none() && (failure.is_some() || interrupted || started.elapsed() > limit) {
            if failure.is_none() {
                failure = Some(if interrupted {
                    "interrupted".to_string()
                } else {
                    format!("run did not finish within {:.0} s", limit.as_secs_f64())
                });
            }
            stop = Some(OrderedStop::begin(
                &children,
                &statuses,
                clock_index,
                rest_bound_s,
            ));
        }
        if let Some(s) = &mut stop {
            s.advance(&children, &statuses, clock_index, pgid);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let exits: serde_json::Map<String, Value> = children
        .iter()
        .zip(&statuses)
        .map(|((role, _), st)| {
            (
                role.to_string(),
                Value::String(st.map_or("running".into(), describe)),
            )
        })
        .collect();
    let exits = Value::Object(exits);

    let wall_s = started.elapsed().as_secs_f64();
    if let Some(child) = &mut recorder {
        crate::record_cmd::await_recorder(child);
    }
    // Every child is gone: remove what the namespace holds in /dev/shm and /tmp/iceoryx2.
    if let Err(e) = namespace.clean() {
        eprintln!("warning: cleaning namespace '{}': {e}", config.namespace);
    }
    let reports: Vec<Value> = Role::ALL
        .iter()
        .map(|r| read_json(&run_dir.join(format!("{r}.json"))))
        .collect();
    // Figures from the record and the plan; a figure that fails is a problem
    // of the report, not of the run, so it is named and the run still counts.
    let mut files = vec![run_dir.join("summary.json"), task_path.clone()];
    let mut figure_error = None;
    let mut recorded = Value::Null;
    if let Some(path) = &recording {
        let opened = record::Recording::open(path);
        recorded = crate::record_cmd::recording_summary(
            &read_json(&run_dir.join("recorder.json")),
            opened.as_ref().ok(),
        );
        match opened {
            Ok(rec) => {
                files.push(path.clone());
                if !args.no_figures && reports[0]["trace_rows"].as_u64().unwrap_or(0) > 0 {
                    let drawn = rec.traces().and_then(|rows| {
                        let record = crate::figures::Record::from_traces(&rows, config.period_s());
                        crate::figures::draw_all(
                            &run_dir,
                            &plan,
                            &record,
                            &config.velocity_limits(),
                        )
                    });
                    match drawn {
                        Ok(paths) => files.extend(paths),
                        Err(e) => figure_error = Some(format!("{e:#}")),
                    }
                }
            }
            Err(e) => figure_error = Some(format!("no recording to draw from: {e:#}")),
        }
    }
    let summary = crate::summary::merge(&crate::summary::RunInfo {
        files: &files,
        figure_error: figure_error.as_deref(),
        plan_ms,
        wall_s,
        wait: config.node.wait.name(),
        floor: args.floor,
        search: plan.search.as_ref(),
        task: &task.name,
        ik: ik_name,
        links: config.links,
        rate_hz: config.rate_hz,
        namespace: &namespace,
        profile: args.profile,
        run_dir: &run_dir,
        failure: failure.as_deref(),
        faults: &faults,
        exits: &exits,
        footprint: &footprint,
        recording: &recorded,
        arm_sim: &reports[0],
        safety: &reports[1],
        ik_report: &reports[2],
        planner: &reports[3],
        roles: &roles_here,
        link: &read_json(&run_dir.join("link.json")),
    });
    std::fs::write(
        run_dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    if let Some(path) = &args.summary {
        std::fs::write(path, serde_json::to_string_pretty(&summary)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else if !args.quiet {
        print!("{}", crate::summary::human(&summary));
    }
    let ok = summary["ok"].as_bool().unwrap_or(false);
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// `roles` by name, joined by `sep`.
fn role_names(roles: &[Role], sep: &str) -> String {
    roles.iter().map(|r| r.name()).collect::<Vec<_>>().join(sep)
}
