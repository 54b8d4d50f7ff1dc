//! The run folder of `polyarm run`: named by task, time and (on a split
//! stack) the half's roles, with the configuration and task every process loads.

use std::path::PathBuf;

use anyhow::Context;
use config::Role;

use crate::args::RunArgs;
use crate::prepare::Prepared;

/// The time now, UTC, as `YYYYMMDD-HHMMSS`.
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

/// The run folder and the files every process loads from it.
pub struct RunFiles {
    pub dir: PathBuf,
    /// The merged configuration, `stack.toml`.
    pub config: PathBuf,
    /// The task as planned, `task.toml`.
    pub task: PathBuf,
}

impl RunFiles {
    pub(crate) fn create(args: &RunArgs, prepared: &Prepared) -> anyhow::Result<Self> {
        let Prepared { config, task, .. } = prepared;
        // A half's folder names its roles: two halves on one machine never share one.
        let half = if config.link.linked() {
            format!("-{}", role_names(&config.link.roles, "+"))
        } else {
            String::new()
        };
        let dir = args
            .out
            .join(format!("{}-{}{half}", task.name, timestamp()));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let config_path = dir.join("stack.toml");
        std::fs::write(&config_path, config.to_toml())?;
        let task_path = dir.join("task.toml");
        std::fs::write(&task_path, toml::to_string(task)?)?;
        Ok(Self {
            dir,
            config: config_path,
            task: task_path,
        })
    }
}

/// `roles` by name, joined by `sep`.
pub(crate) fn role_names(roles: &[Role], sep: &str) -> String {
    roles.iter().map(|r| r.name()).collect::<Vec<_>>().join(sep)
}
