//! The command line of `polyarm run`, and the IK it starts.

use std::path::PathBuf;

use planner::ProfileName;

use crate::split_args::SplitArgs;

/// Default task of `polyarm run` and of `cargo run --release`.
pub const DEFAULT_TASK: &str = "bottle";
/// Where `--live` listens when it is given no address.
pub const DEFAULT_LIVE_ADDR: &str = "127.0.0.1:8765";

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
    /// Serve the run live to Foxglove over WebSocket on ADDR (default
    /// 127.0.0.1:8765: this host only; give 0.0.0.0:PORT to serve others),
    /// from an observer process beside the recorder (docs/live.md).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_LIVE_ADDR)]
    pub live: Option<std::net::SocketAddr>,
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

/// The IK `polyarm run` starts: a built-in one, or none (`external`). The
/// solvers are [`config::IkSolver`]'s, with their names and help.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IkChoice {
    BuiltIn(config::IkSolver),
    /// Start every process but the IK; wait for one started by hand.
    External,
}

impl IkChoice {
    pub fn name(self) -> &'static str {
        match self {
            IkChoice::BuiltIn(solver) => solver.name(),
            IkChoice::External => "external",
        }
    }
}

impl clap::ValueEnum for IkChoice {
    fn value_variants<'a>() -> &'a [Self] {
        use config::IkSolver::{Nn, Pinv, Polygon};
        &[
            IkChoice::BuiltIn(Polygon),
            IkChoice::BuiltIn(Pinv),
            IkChoice::BuiltIn(Nn),
            IkChoice::External,
        ]
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        match self {
            IkChoice::BuiltIn(solver) => solver.to_possible_value(),
            IkChoice::External => Some(
                clap::builder::PossibleValue::new("external")
                    .help("Start every process but the IK; wait for one started by hand"),
            ),
        }
    }
}

impl From<config::IkSolver> for IkChoice {
    fn from(solver: config::IkSolver) -> Self {
        IkChoice::BuiltIn(solver)
    }
}
