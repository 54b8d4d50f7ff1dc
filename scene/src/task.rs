//! Task files: TOML scenarios in `tasks/`, also compiled in by name.

use std::path::Path;

use kinematics::Profile;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Tasks shipped in `tasks/`, compiled in so `--task NAME` works from any directory.
pub const BUILTIN: &[(&str, &str)] = &[
    ("point", include_str!("../../tasks/point.toml")),
    ("circle", include_str!("../../tasks/circle.toml")),
    (
        "structure-change",
        include_str!("../../tasks/structure-change.toml"),
    ),
    ("bottle", include_str!("../../tasks/bottle.toml")),
    ("line-first", include_str!("../../tasks/line-first.toml")),
    ("point-floor", include_str!("../../tasks/point-floor.toml")),
];

/// Profile names in task files and on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum ProfileName {
    /// The paper's sinusoid (eqs 27, 33, 38).
    #[default]
    Paper,
    /// τ − sin(2πτ)/2π: zero acceleration at both ends.
    Cycloid,
    /// 10τ³ − 15τ⁴ + 6τ⁵: zero acceleration at both ends.
    Quintic,
}

impl ProfileName {
    pub fn profile(self) -> Profile {
        match self {
            ProfileName::Paper => Profile::Sinusoid,
            ProfileName::Cycloid => Profile::Cycloid,
            ProfileName::Quintic => Profile::Quintic,
        }
    }
}

/// Units of positions in a task: metres, or fractions of the reach n·l.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    #[default]
    M,
    Reach,
}

/// The arm's shape at the start. Either shape parameters or a tip (solved exactly).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartSpec {
    /// Structure name (`P6`, `P5L2`, …); `Pn` is the pure arc of the configured arm.
    pub structure: String,
    /// α; with `rotation` (θ_rm, rad), unless `tip` is given.
    #[serde(default)]
    pub extension: Option<f64>,
    #[serde(default)]
    pub rotation: Option<f64>,
    /// θ_rk, rad.
    #[serde(default)]
    pub line_angle: f64,
    /// Tip position, in the task's units.
    #[serde(default)]
    pub tip: Option<[f64; 2]>,
}

/// One stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum StageSpec {
    /// Extend/rotate the current structure to new shape parameters (eqs 27, 33).
    Shape {
        #[serde(default)]
        extension: Option<f64>,
        #[serde(default)]
        rotation: Option<f64>,
        #[serde(default)]
        line_angle: Option<f64>,
        #[serde(default)]
        duration: Option<f64>,
        #[serde(default)]
        profile: Option<ProfileName>,
    },
    /// P_m L_k → P_{m+1} L_{k−1} (section III.C), or L_k P_m → L_{k−1} P_{m+1}.
    Grow {
        #[serde(default)]
        duration: Option<f64>,
        #[serde(default)]
        profile: Option<ProfileName>,
    },
    /// P_{m+1} L_{k−1} → P_m L_k, or L_{k−1} P_{m+1} → L_k P_m.
    Shrink {
        /// Direction θ_rk (rad) of the new line when shrinking a pure arc P_n;
        /// a structure that has a line keeps its own.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        line_angle: Option<f64>,
        /// Shrinking a pure arc P_n: true puts the new line link at the base
        /// (L_1 P_{n−1}), false at the tip (P_{n−1} L_1). A structure that has a
        /// line keeps its own order.
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        line_first: bool,
        #[serde(default)]
        duration: Option<f64>,
        #[serde(default)]
        profile: Option<ProfileName>,
    },
    /// Tip along a straight line to `target`, holding the current structure.
    Line {
        target: [f64; 2],
        #[serde(default)]
        duration: Option<f64>,
        #[serde(default)]
        profile: Option<ProfileName>,
    },
    /// Tip along a straight line back to where it started the task.
    Home {
        #[serde(default)]
        duration: Option<f64>,
        #[serde(default)]
        profile: Option<ProfileName>,
    },
    /// Tip around a circle (eqs 36–38): φ = start_angle + turn·s(t/T).
    Circle {
        centre: [f64; 2],
        radius: f64,
        #[serde(default)]
        start_angle: f64,
        #[serde(default = "full_turn")]
        turn: f64,
        #[serde(default)]
        duration: Option<f64>,
        #[serde(default)]
        profile: Option<ProfileName>,
    },
    /// Stay still.
    Hold { duration: f64 },
}

fn full_turn() -> f64 {
    std::f64::consts::TAU
}

/// A task file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Links the task is written for; `None` runs on any arm.
    #[serde(default)]
    pub links: Option<usize>,
    /// Link length the task is written for, metres.
    #[serde(default)]
    pub link_length: Option<f64>,
    #[serde(default)]
    pub units: Units,
    /// Default profile of every stage.
    #[serde(default)]
    pub profile: ProfileName,
    /// Repeat the stages until the run's duration is over.
    #[serde(default)]
    pub repeat: bool,
    /// Seconds to hold the final setpoint after the last stage.
    #[serde(default = "default_settle")]
    pub settle_s: f64,
    pub start: StartSpec,
    /// Stages in order; may be empty when `inspect` points are given.
    #[serde(rename = "stage", default)]
    pub stages: Vec<StageSpec>,
    /// Obstacles, each an open or closed polyline in the task's units.
    #[serde(rename = "obstacle", default)]
    pub obstacles: Vec<ObstacleSpec>,
    /// Points the tip must visit, in order, in the task's units. With no
    /// `[[stage]]`, the planner searches for the stages that reach them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inspect: Vec<[f64; 2]>,
    /// Settings of that search.
    #[serde(default)]
    pub search: SearchSpec,
}

/// How the planner searches for stages (see [`crate::search`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchSpec {
    /// Smallest distance every link keeps from every obstacle and every
    /// non-adjacent link throughout the found stages, in the task's units.
    #[serde(default = "default_search_clearance")]
    pub clearance: f64,
    /// Duration of every found stage, s; derived from the velocity limits (eq 32) if absent.
    #[serde(default)]
    pub stage_duration: Option<f64>,
    /// Stage motions the search may check before it gives up.
    #[serde(default = "default_max_checks")]
    pub max_checks: usize,
    /// Whether a pure arc may shrink line first (L_1 P_{n−1}, the line at
    /// the base), besides arc first. False restricts the search to the
    /// arc-first chain P_n → P_{n−1} L_1 → … (the search before line-first
    /// changes, kept to compare costs).
    #[serde(default = "default_line_first")]
    pub line_first: bool,
}

impl Default for SearchSpec {
    fn default() -> Self {
        Self {
            clearance: default_search_clearance(),
            stage_duration: None,
            max_checks: default_max_checks(),
            line_first: default_line_first(),
        }
    }
}

fn default_line_first() -> bool {
    true
}

fn default_search_clearance() -> f64 {
    0.1
}

fn default_max_checks() -> usize {
    // The bottle takes 5922 with line-first changes (2876 without).
    12000
}

/// One obstacle: a polyline (repeat the first point to close it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    pub points: Vec<[f64; 2]>,
    /// Units of its points when not the task's: a floor in metres under a
    /// task written in fractions of the reach stays as near the base on
    /// every arm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub units: Option<Units>,
}

fn default_settle() -> f64 {
    0.1
}

/// Why a task could not be loaded.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum TaskError {
    #[error("no task named '{name}' (built in: {known}) and no such file")]
    Unknown { name: String, known: String },
    #[error("cannot read task {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("task {source_name}: {reason}")]
    Parse { source_name: String, reason: String },
}

impl TaskSpec {
    /// A built-in name, or a path to a TOML file.
    ///
    /// # Errors
    /// [`TaskError`] naming the task or file and the problem.
    pub fn load(name_or_path: &str) -> Result<Self, TaskError> {
        if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Self::parse(name_or_path, text);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(TaskError::Unknown {
                name: name_or_path.to_string(),
                known: BUILTIN
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|e| TaskError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::parse(&path.display().to_string(), &text)
    }

    /// # Errors
    /// [`TaskError::Parse`] with the TOML error on one line.
    pub fn parse(source_name: &str, text: &str) -> Result<Self, TaskError> {
        toml::from_str(text).map_err(|e| TaskError::Parse {
            source_name: source_name.to_string(),
            reason: e
                .to_string()
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" "),
        })
    }

    /// The hash the processes compare to check that they run the same task
    /// (`StateHeader::task_hash`): FNV-1a of [`TaskSpec::canonical_toml`].
    pub fn hash(&self) -> u64 {
        config::fnv1a(self.canonical_toml().as_bytes())
    }

    /// The task as TOML, field by field in a fixed order: what the processes
    /// hash to check that they run the same task.
    pub fn canonical_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}
