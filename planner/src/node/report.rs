//! What the planner reports at the end of a run: its plan, and how the
//! arm's tip tracked it.

use serde::Serialize;

use crate::plan::Plan;
use scene::ProfileName;

#[derive(Debug, Default, Serialize)]
pub(super) struct Report {
    pub(super) task: String,
    pub(super) profile: Option<ProfileName>,
    pub(super) planned_s: f64,
    pub(super) stages: Vec<StageReport>,
    /// Largest planned |q̇_i| / limit, from sampling the plan.
    pub(super) planned_max_joint_speed_ratio: f64,
    /// States tracked, and of those the ones of a new task cycle (a hold or a
    /// brake repeats the task cycle of the state before it).
    pub(super) tracked_cycles: u64,
    pub(super) tracked_task_cycles: u64,
    #[serde(skip)]
    pub(super) last_tracked_run_cycle: Option<i64>,
    /// `planner/tracking` messages that could not be sent.
    pub(super) tracking_send_errors: u64,
    pub(super) max_tip_error_m: f64,
    pub(super) rms_tip_error_m: f64,
    /// Over cycles with no late, missing or stale command in the last
    /// `bus::messages::SETTLE_CYCLES`: the tracking of the method itself.
    pub(super) undisturbed_cycles: u64,
    pub(super) max_tip_error_undisturbed_m: f64,
    pub(super) final_tip_error_m: f64,
    /// Per inspection point: how near the arm's actual tip came, m.
    pub(super) inspection: Vec<InspectionReport>,
    /// What the stage search did, when the task left the stages to it.
    pub(super) search: Option<crate::SearchReport>,
    /// Time from a state's arrival to its setpoint's send, ns.
    pub(super) compute_ns: bus::stats::Percentiles,
    /// States dropped as malformed (wrong length, non-finite), and valid ones
    /// superseded by a newer state in the same wake.
    pub(super) bad_states: u64,
    pub(super) superseded_states: u64,
    /// States on which the arm braked (task time stood still).
    pub(super) held_cycles: u64,
    /// Setpoints sent again because task time stood still (warm-up, braking).
    pub(super) resent_setpoints: u64,
    pub(super) lead_cycles: u32,
    pub(super) completed: bool,
}

#[derive(Debug, Serialize)]
pub(super) struct InspectionReport {
    pub(super) point: [f64; 2],
    pub(super) nearest_m: f64,
}

#[derive(Debug, Serialize)]
pub(super) struct StageReport {
    pub(super) kind: &'static str,
    pub(super) start_s: f64,
    pub(super) duration_s: f64,
    pub(super) end_structure: String,
}

impl Report {
    /// The report before the run: the plan's stages and inspection points.
    pub(super) fn new(
        task: &str,
        profile: Option<ProfileName>,
        plan: &Plan,
        planned_ratio: f64,
        config: &config::StackConfig,
    ) -> Self {
        Report {
            task: task.to_owned(),
            profile,
            planned_s: plan.motion_s,
            planned_max_joint_speed_ratio: planned_ratio,
            search: plan.search.clone(),
            inspection: plan
                .scene
                .inspect
                .iter()
                .map(|p| InspectionReport {
                    point: [p.x, p.y],
                    nearest_m: f64::INFINITY,
                })
                .collect(),
            stages: plan
                .stages
                .iter()
                .map(|s| StageReport {
                    kind: s.label(),
                    start_s: s.start_s,
                    duration_s: s.duration_s,
                    end_structure: s.end_structure.to_string(),
                })
                .collect(),
            lead_cycles: config.lead_cycles(),
            ..Default::default()
        }
    }
}
