//! The configuration's types: every section, its keys, their defaults, and
//! what the processes derive from them (cycles, limits, the stack hash).

use serde::{Deserialize, Serialize};

use crate::link::LinkConfig;
use crate::ConfigError;

/// Which IK process drives the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum IkSolver {
    /// Exact VSRP inverse (safeguarded Newton on the chord, paper-notes §3).
    #[default]
    Polygon,
    /// Damped Jacobian pseudo-inverse (eqs 3–4).
    Pinv,
    /// The paper's neural network (eq 23) and its calculator (`ik::nn`).
    Nn,
}

impl IkSolver {
    pub fn name(self) -> &'static str {
        match self {
            IkSolver::Polygon => "polygon",
            IkSolver::Pinv => "pinv",
            IkSolver::Nn => "nn",
        }
    }
    pub fn code(self) -> u32 {
        self as u32
    }
}

/// A limit given once for all joints or once per joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PerJoint {
    All(f64),
    Each(Vec<f64>),
}

impl PerJoint {
    /// The n per-joint values.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] when a list has the wrong length or a value is not finite and > 0.
    pub fn resolve(&self, key: &str, links: usize) -> Result<Vec<f64>, ConfigError> {
        let values = self.resolve_signed(key, links)?;
        if let Some(bad) = values.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
            return Err(ConfigError::Invalid {
                key: key.to_string(),
                reason: format!("{bad} is not a finite positive limit"),
            });
        }
        Ok(values)
    }

    /// The n per-joint values, any finite sign (joint-position bounds).
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] when a list has the wrong length or a value is not finite.
    pub fn resolve_signed(&self, key: &str, links: usize) -> Result<Vec<f64>, ConfigError> {
        let values = match self {
            PerJoint::All(v) => vec![*v; links],
            PerJoint::Each(v) if v.len() == links => v.clone(),
            PerJoint::Each(v) => {
                return Err(ConfigError::Invalid {
                    key: key.to_string(),
                    reason: format!("has {} entries, the arm has {links} joints", v.len()),
                })
            }
        };
        if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
            return Err(ConfigError::Invalid {
                key: key.to_string(),
                reason: format!("{bad} is not finite"),
            });
        }
        Ok(values)
    }
}

/// `[ik]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct IkConfig {
    /// `polygon`, `pinv` or `nn`. Not part of the stack hash: IKs are swapped live.
    pub solver: IkSolver,
    /// With `nn`: a weights file (`docs/nn-weights.md`); unset, the built-in
    /// network trained for the arm's n.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nn_weights: Option<std::path::PathBuf>,
}

/// `[limits]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsConfig {
    /// |q̇_i| bound, rad/s, one number or one per joint (typical 0.5–5).
    pub joint_velocity: PerJoint,
    /// |q̈_i| bound, rad/s², one number or one per joint (typical 2–50).
    pub joint_acceleration: PerJoint,
    /// Lower joint-angle bound q_min, rad, one number or one per joint; unset: none.
    pub joint_position_min: Option<PerJoint>,
    /// Upper joint-angle bound q_max, rad, one number or one per joint; unset: none.
    pub joint_position_max: Option<PerJoint>,
    /// Margin kept inside the position bounds, rad (typical 0.01–0.1).
    pub position_margin: f64,
}

impl Default for LimitsConfig {
    fn default() -> Self {
        Self {
            joint_velocity: PerJoint::All(3.0),
            joint_acceleration: PerJoint::All(30.0),
            joint_position_min: None,
            joint_position_max: None,
            position_margin: 0.02,
        }
    }
}

/// `[safety]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Fraction of the joint tracking error removed per cycle, in (0, 1]:
    /// K = gain·rate_hz in `q̇ = q̇_ref + K·(q_ref − q)`. 1 is deadbeat (typical 0.2–1).
    pub feedback_gain: f64,
    /// Weight w of the tip-velocity term ½w‖J q̇ − ẋ_ref‖², 1/m² (typical 1–100).
    pub tip_weight: f64,
    /// σ_min of J, in m, below which the allowed tip speed shrinks (typical
    /// 0.02–0.2·l; 0 disables the singularity row).
    pub singular_sigma: f64,
    /// Optional absolute cap on the tip speed per axis, m/s; unset: none.
    pub max_tip_speed: Option<f64>,
    /// Barrier rows in the QP: the nearest (link, obstacle segment) pairs and
    /// pairs of links that share no joint get one each (0–64; typical 4–16).
    pub barrier_rows: usize,
    /// γ of the barrier `nᵀJ_j q̇ ≥ −γ(d − d_safe)`, 1/s (typical 5–50).
    pub barrier_rate: f64,
    /// d_safe, the clearance the barrier keeps, m (typical 0.02–0.1·l).
    pub clearance_m: f64,
    /// The distance every two links that share no joint keep, m.
    pub self_clearance_m: f64,
    /// Pairs farther apart than this get no row, m.
    pub activation_m: f64,
    /// Solve the QP exactly through its small dual (box rows, then binding
    /// tip and barrier rows) before trying Clarabel (false: Clarabel every time).
    pub active_set: bool,
    /// The certificate's work a cycle, in link-ticks (simulated plan ticks ×
    /// links): a command not shown safe within it is refused and the brake
    /// goes out, so a cycle's cost is bounded (≥ 1; see `safety::certify`).
    pub certificate_budget: u64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            feedback_gain: 0.5,
            tip_weight: 10.0,
            singular_sigma: 0.05,
            max_tip_speed: None,
            barrier_rows: 8,
            barrier_rate: 20.0,
            clearance_m: 0.05,
            self_clearance_m: 0.01,
            activation_m: 0.5,
            active_set: true,
            certificate_budget: 10_000,
        }
    }
}

/// `[arm]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ArmConfig {
    /// First-order actuator lag τ, seconds; 0 applies commands exactly (typical 0–0.02).
    pub actuator_lag_s: f64,
}

/// `[node]`: how every process waits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NodeConfig {
    /// `event` (block), `spin` (poll with yield) or `hybrid` (block until the
    /// input is nearly due, then poll); see `bus::wait`.
    pub wait: crate::WaitStrategy,
    /// hybrid: start polling this long before an input is due, µs: more than
    /// the machine's wake-up latency (typical 50–300; at most 40 % of the
    /// period is used).
    pub wake_early_us: u64,
    /// hybrid: poll until this long after the input was due (or, for an
    /// answer in flight, after polling began), then block, µs (typical
    /// 50–500; at most 40 % of the period is used).
    pub spin_budget_us: u64,
    /// Whether each process is pinned to a CPU and runs SCHED_FIFO: `auto`
    /// (where the machine permits it), `true` (ask, and report a refusal)
    /// or `false`; see `bus::sched::realtime_choice`.
    pub realtime: RealtimeMode,
}

/// `node.realtime`. In TOML `"auto"`, `true` or `false`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RealtimeMode {
    /// SCHED_FIFO and a CPU per process where this user may have them (root,
    /// CAP_SYS_NICE or an rtprio limit) and every spin is bounded; else the
    /// normal scheduler, said in one line at start.
    #[default]
    Auto,
    /// Ask for them; a refusal is logged and reported, and the process carries on.
    On,
    /// The normal scheduler.
    Off,
}

impl Serialize for RealtimeMode {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match self {
            RealtimeMode::Auto => serializer.serialize_str("auto"),
            RealtimeMode::On => serializer.serialize_bool(true),
            RealtimeMode::Off => serializer.serialize_bool(false),
        }
    }
}

impl<'de> Deserialize<'de> for RealtimeMode {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Flag(bool),
            Word(String),
        }
        match Raw::deserialize(deserializer)? {
            Raw::Flag(true) => Ok(RealtimeMode::On),
            Raw::Flag(false) => Ok(RealtimeMode::Off),
            Raw::Word(w) if w == "auto" => Ok(RealtimeMode::Auto),
            Raw::Word(w) if w == "true" => Ok(RealtimeMode::On),
            Raw::Word(w) if w == "false" => Ok(RealtimeMode::Off),
            Raw::Word(w) => Err(serde::de::Error::custom(format!(
                "node.realtime = {w:?}: expected \"auto\", true or false"
            ))),
        }
    }
}

impl Default for NodeConfig {
    fn default() -> Self {
        Self {
            wait: crate::WaitStrategy::Hybrid,
            wake_early_us: 100,
            spin_budget_us: 100,
            realtime: RealtimeMode::Auto,
        }
    }
}

/// The default lead, from the bench (README, "Latency"): at 1 kHz on a
/// 2-core VM, 2 cycles gave the lowest p99 and the fewest lead misses of
/// 1, 2 and 4, at the same CPU; the planner's and the IK's two wake-ups
/// and compute need far less than one period, but this VM stalls them.
/// As a time: 2 ms, the lead at every rate (`lead_ms`).
pub const DEFAULT_LEAD_CYCLES: u32 = 2;
pub const DEFAULT_LEAD_MS: f64 = 2.0;

/// The default deadline, 3 ms: 3 cycles at 1 kHz, as it always was.
pub const DEFAULT_DEADLINE_MS: f64 = 3.0;

/// The most cycles a deadline may span (the certificate checks a plan per
/// cycle of it: its cost grows with it).
pub const MAX_DEADLINE_CYCLES: u32 = 100;

/// The largest lead: the references ahead, plus a deadline's worth re-sent
/// after a brake, stay well inside the 128-sample subscriber buffer.
pub const MAX_LEAD_CYCLES: u32 = 64;

/// The whole stack's configuration. Every process loads the same file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StackConfig {
    /// n, number of links (2–1024).
    pub links: usize,
    /// l, link length in metres (typical 0.05–2).
    pub link_length: f64,
    /// Control rate set by `arm_sim`, Hz (1–20000; typical 500–4000).
    pub rate_hz: f64,
    /// Names the stack: services `polyarm/<namespace>/…`, files `iox2_<namespace>_…`.
    /// 1–32 characters of `[A-Za-z0-9_-]`.
    pub namespace: String,
    /// How long without fresh input before `safety` brakes and `arm_sim`
    /// stops holding its last command, ms. In cycles (what the processes
    /// count) it is rounded up: [`StackConfig::deadline_cycles`], 1–100 of
    /// them. The old `deadline_cycles = N` is read as N periods, with a
    /// warning.
    pub deadline_ms: f64,
    /// How far ahead the planner and the IK work, ms: on a state of task cycle
    /// r they produce the reference for r + lead, which `safety` keeps until
    /// that state comes. Then the sense→act path is arm_sim → safety →
    /// arm_sim, two hops; 0 is lockstep, four hops every cycle. In cycles it
    /// is rounded up: [`StackConfig::lead_cycles`], 0–64 of them. The old
    /// `lead_cycles = N` is read as N periods, with a warning.
    pub lead_ms: f64,
    /// How long `arm_sim` waits for the loop to close before giving up, seconds.
    pub startup_timeout_s: f64,
    /// Shared memory the stack may take in /dev/shm, MiB; absent: what /dev/shm
    /// has free. `polyarm run` refuses to start a stack that would not fit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shm_limit_mib: Option<f64>,
    pub ik: IkConfig,
    pub limits: LimitsConfig,
    pub safety: SafetyConfig,
    pub arm: ArmConfig,
    pub node: NodeConfig,
    /// The half of a stack split over two hosts (see [`crate::link`]).
    pub link: LinkConfig,
    /// One line each for what `load` read in an older form (printed by the
    /// launcher and by each process that loads the file); never serialised.
    #[serde(skip)]
    pub warnings: Vec<String>,
}

impl Default for StackConfig {
    fn default() -> Self {
        Self {
            links: 6,
            link_length: 1.0,
            rate_hz: 1000.0,
            namespace: "main".to_string(),
            deadline_ms: DEFAULT_DEADLINE_MS,
            lead_ms: DEFAULT_LEAD_MS,
            startup_timeout_s: 20.0,
            shm_limit_mib: None,
            ik: IkConfig::default(),
            limits: LimitsConfig::default(),
            safety: SafetyConfig::default(),
            arm: ArmConfig::default(),
            node: NodeConfig::default(),
            link: LinkConfig::default(),
            warnings: Vec::new(),
        }
    }
}

impl StackConfig {
    /// The deadline in cycles: `deadline_ms` rounded up to whole periods
    /// (at least 1). What safety, arm_sim and the certificate count (H).
    pub fn deadline_cycles(&self) -> u32 {
        ms_to_cycles(self.deadline_ms, self.rate_hz).max(1)
    }

    /// The lead in cycles: `lead_ms` rounded up to whole periods (0: lockstep).
    pub fn lead_cycles(&self) -> u32 {
        ms_to_cycles(self.lead_ms, self.rate_hz)
    }

    /// The config as TOML (what `polyarm --show-default-config` prints).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Cycle period, seconds.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Per-joint velocity limits (validated at load).
    pub fn velocity_limits(&self) -> Vec<f64> {
        self.limits
            .joint_velocity
            .resolve("limits.joint_velocity", self.links)
            .unwrap_or_else(|_| vec![0.0; self.links])
    }

    /// Per-joint acceleration limits (validated at load).
    pub fn acceleration_limits(&self) -> Vec<f64> {
        self.limits
            .joint_acceleration
            .resolve("limits.joint_acceleration", self.links)
            .unwrap_or_else(|_| vec![0.0; self.links])
    }

    /// Per-joint position bounds (−∞/+∞ where unset).
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] on a bad list.
    pub fn position_limits(&self) -> Result<(Vec<f64>, Vec<f64>), ConfigError> {
        let n = self.links;
        let lo = match &self.limits.joint_position_min {
            Some(p) => p.resolve_signed("limits.joint_position_min", n)?,
            None => vec![f64::NEG_INFINITY; n],
        };
        let hi = match &self.limits.joint_position_max {
            Some(p) => p.resolve_signed("limits.joint_position_max", n)?,
            None => vec![f64::INFINITY; n],
        };
        Ok((lo, hi))
    }

    /// FNV-1a over the canonical TOML of everything that must agree across the
    /// stack. `ik.solver` is left out: it is the one thing a live swap changes;
    /// so is `startup_timeout_s`, which only arm_sim reads (`polyarm run --ik
    /// external` raises it, and an IK started by hand need not know), and the
    /// `link` table, which says which half of a split stack this host runs.
    pub fn stack_hash(&self) -> u64 {
        let mut shared = self.clone();
        shared.ik = IkConfig::default();
        shared.startup_timeout_s = Self::default().startup_timeout_s;
        // The two halves of a split stack differ in it, and only in it.
        shared.link = LinkConfig::default();
        fnv1a(shared.to_toml().as_bytes())
    }
}

/// 64-bit FNV-1a: stable across processes and builds, unlike `DefaultHasher`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// `ms` at `rate_hz` in whole periods, rounded up (a hair of rounding below
/// a whole number of periods counts as that number).
pub fn ms_to_cycles(ms: f64, rate_hz: f64) -> u32 {
    let cycles = (ms * 1e-3 * rate_hz - 1e-9).ceil();
    if cycles.is_finite() && cycles > 0.0 {
        cycles.min(f64::from(u32::MAX)) as u32
    } else {
        0
    }
}
