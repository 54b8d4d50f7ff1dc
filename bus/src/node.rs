//! What every process does the same way: its common arguments, logging,
//! configuration loading, and its JSON report. The loop is `crate::runtime`.

use serde::Serialize;
use std::path::{Path, PathBuf};

use crate::config::{ConfigError, StackConfig};

/// Arguments shared by all four processes (`planner`, `ik`, `safety`, `arm_sim`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CommonArgs {
    /// Stack configuration file (TOML); compiled-in defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override one key, e.g. `--set limits.joint_velocity=1.5` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Namespace of the stack (same as `--set namespace=…`).
    #[arg(long)]
    pub namespace: Option<String>,
    /// Write this process's end-of-run report here (JSON).
    #[arg(long)]
    pub report: Option<PathBuf>,
}

impl CommonArgs {
    /// Loads the config, and sets this process's half of a split stack
    /// ([`crate::half::set_half`]), so that it opens crossing topics with
    /// room for the link's ports, as every process of its half does.
    ///
    /// # Errors
    /// [`ConfigError`] from the file or an override.
    pub fn load_config(&self, extra: &[String]) -> Result<StackConfig, ConfigError> {
        let mut overrides = self.set.clone();
        overrides.extend_from_slice(extra);
        if let Some(ns) = &self.namespace {
            overrides.push(format!("namespace=\"{ns}\""));
        }
        let config = StackConfig::load(self.config.as_deref(), &overrides)?;
        crate::half::set_half(&config.link);
        Ok(config)
    }
}

/// Logs to stderr, filtered by RUST_LOG (default `info`), prefixed with the role.
pub fn init_logging(role: &'static str) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .compact()
        .try_init();
    tracing::debug!(role, "logging started");
    // iceoryx2 logs through its own logger; keep it to warnings and above.
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Warn);
}

/// Writes `report` as pretty JSON to `path` (atomically: temp file, then rename).
///
/// # Errors
/// I/O errors, with the path.
pub fn write_report<T: Serialize>(path: &Path, report: &T) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(report).map_err(std::io::Error::other)?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}

/// Exit status of a process: 0, or 1 with a one-line `error:` message on stderr.
pub fn exit_code(result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", chain.join(": "));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The common end of a node: write its report (if asked), then return its
/// failure, if any.
///
/// # Errors
/// The node's failure, or the report's I/O error.
pub fn finish<T: Serialize>(
    report_path: Option<&Path>,
    report: &T,
    failure: Option<anyhow::Error>,
) -> anyhow::Result<()> {
    if let Some(path) = report_path {
        write_report(path, report)
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// What [`apply_realtime`] was granted, for the process's report.
#[derive(Debug, Clone, Default, Serialize, PartialEq, Eq)]
pub struct Realtime {
    /// CPU the process was pinned to.
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority granted.
    pub fifo_priority: Option<i32>,
    /// Runs as SCHED_IDLE: a stage off the sense→act path (see [`apply_background`]).
    pub background: bool,
    /// Why something was refused (e.g. EPERM without CAP_SYS_NICE).
    pub refused: Vec<String>,
}

/// For the planner and the IK when they work ahead (`lead_cycles` > 0) with
/// a hybrid wait: SCHED_IDLE, so that their wake-up on a state never preempts
/// `safety` or `arm_sim` while those two poll for each other; they run in
/// the rest of the period, which the lead gives them. Best effort: a refusal
/// is logged and reported. Any process may lower itself; none needs a privilege.
pub fn apply_background(config: &StackConfig, granted: &mut Realtime) {
    let wanted = config.lead_cycles > 0
        && config.node.wait == crate::wait::WaitStrategy::Hybrid
        && !config.node.realtime;
    if !wanted {
        return;
    }
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: a plain syscall on this process with a valid param.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } == 0 {
        granted.background = true;
    } else {
        let why = format!("SCHED_IDLE: {}", std::io::Error::last_os_error());
        tracing::warn!("background scheduling refused, carrying on: {why}");
        granted.refused.push(why);
    }
}

/// Best effort when `node.realtime` is set: pin to CPU `slot % cpus` and ask
/// for SCHED_FIFO at `priority`. Refusals are logged and returned, never fatal.
pub fn apply_realtime(config: &StackConfig, slot: usize, priority: i32) -> Realtime {
    let mut granted = Realtime::default();
    if !config.node.realtime {
        return granted;
    }
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cpu = slot % cpus;
    // SAFETY: cpu_set_t is plain data; the calls only read the set and param.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
            granted.cpu = Some(cpu);
        } else {
            granted.refused.push(format!(
                "pin to CPU {cpu}: {}",
                std::io::Error::last_os_error()
            ));
        }
        let param = libc::sched_param {
            sched_priority: priority,
        };
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
            granted.fifo_priority = Some(priority);
        } else {
            granted.refused.push(format!(
                "SCHED_FIFO {priority}: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    for r in &granted.refused {
        tracing::warn!("realtime refused, carrying on: {r}");
    }
    granted
}
