//! What every process does the same way: its common arguments, logging,
//! configuration loading, its lifecycle ([`run_node`]), the checks of its
//! inputs ([`InputGuard`]) and its JSON report. The loop is `crate::runtime`.

mod guard;
mod lifecycle;

pub use crate::process::{Process, Scheduling};
pub use guard::{InputGuard, Mismatch};
pub use lifecycle::{run_node, Envelope, NodeProgram, Wiring};

use serde::Serialize;
use std::path::{Path, PathBuf};

use config::{ConfigError, StackConfig};

/// Arguments shared by every process of the stack.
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
    /// Loads the config and logs its warnings. The process then opens its
    /// node and ports in `bus::Namespace::of(&config)`.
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
        for warning in &config.warnings {
            tracing::warn!("{warning}");
        }
        Ok(config)
    }
}

/// Logs to stderr, filtered by RUST_LOG (default `info`), prefixed with the role.
pub fn init_logging(role: &str) {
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

pub use crate::sched::{apply_realtime, Realtime};
