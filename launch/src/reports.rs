//! What the processes of a run wrote into its folder: each stage's report
//! at its exit, read back by role.

use std::path::Path;

use config::Role;
use serde_json::Value;

/// The JSON in `path`; null if there is none or it does not parse.
pub fn read_json(path: &Path) -> Value {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null)
}

/// What each stage process reported at its exit (`<role>.json` in the run
/// folder); null for a role that wrote none.
pub struct Reports {
    by_role: Vec<(Role, Value)>,
}

impl Reports {
    /// Reads every role's report from `run_dir`.
    pub fn read(run_dir: &Path) -> Self {
        Self {
            by_role: Role::ALL
                .into_iter()
                .map(|r| (r, read_json(&run_dir.join(format!("{}.json", r.name())))))
                .collect(),
        }
    }

    /// The report of `role`.
    pub fn of(&self, role: Role) -> &Value {
        self.by_role
            .iter()
            .find(|(r, _)| *r == role)
            .map_or(&Value::Null, |(_, v)| v)
    }
}
