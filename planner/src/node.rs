//! The planner process: wakes on each arm state and publishes the setpoint
//! `lead_cycles` ahead. Its setpoints depend on task time alone, so it can
//! work ahead of the arm: on a state of task cycle r it sends the one for
//! r + lead, and when r stands still (warm-up, braking) it sends the whole
//! window r..=r + lead again, so that an IK that has just started (a swap, a
//! respawn) gets every setpoint `safety` still needs.

use anyhow::bail;
use bus::messages::{flags, phase, state_flags, SetpointMsg, Stamps, StateHeader, TrackingMsg};
use bus::node::{finish, init_logging, CommonArgs};
use bus::ports::{SetpointOutlet, SliceInlet, StructOutlet};
use bus::runtime::{Flow, RuntimeBuilder, Stage, Wake};
use bus::time::now_ns;
use kinematics::{Arm, Order};
use serde::Serialize;

use crate::plan::Plan;
use scene::{ProfileName, TaskSpec};

/// `planner [--task NAME|FILE] [--profile …] [--duration S]` + the common arguments.
#[derive(Debug, clap::Parser)]
#[command(name = "planner", about = "polyarm planner: task → tip setpoints")]
pub struct Args {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Built-in task name or task file.
    #[arg(long, default_value = "bottle")]
    pub task: String,
    /// Override every stage's time profile.
    #[arg(long, value_enum)]
    pub profile: Option<ProfileName>,
    /// End the run after this many seconds of task time (default: the task's length).
    #[arg(long)]
    pub duration: Option<f64>,
    /// The bench's copy-forward floor (set by `polyarm bench` alone): refuses
    /// to run beside an arm_sim that is not the floor's.
    #[arg(long, hide = true)]
    pub floor: bool,
}

#[derive(Debug, Default, Serialize)]
struct Report {
    task: String,
    profile: Option<ProfileName>,
    planned_s: f64,
    stages: Vec<StageReport>,
    /// Largest planned |q̇_i| / limit, from sampling the plan.
    planned_max_joint_speed_ratio: f64,
    /// States tracked, and of those the ones of a new task cycle (a hold or a
    /// brake repeats the task cycle of the state before it).
    tracked_cycles: u64,
    tracked_task_cycles: u64,
    #[serde(skip)]
    last_tracked_run_cycle: Option<i64>,
    /// `planner/tracking` messages that could not be sent.
    tracking_send_errors: u64,
    max_tip_error_m: f64,
    rms_tip_error_m: f64,
    /// Over cycles with no late, missing or stale command in the last
    /// `bus::messages::SETTLE_CYCLES`: the tracking of the method itself.
    undisturbed_cycles: u64,
    max_tip_error_undisturbed_m: f64,
    final_tip_error_m: f64,
    /// Per inspection point: how near the arm's actual tip came, m.
    inspection: Vec<InspectionReport>,
    /// What the stage search did, when the task left the stages to it.
    search: Option<crate::SearchReport>,
    /// Time from a state's arrival to its setpoint's send, ns.
    compute_ns: bus::stats::Percentiles,
    /// States dropped as malformed (wrong length, non-finite), and valid ones
    /// superseded by a newer state in the same wake.
    bad_states: u64,
    superseded_states: u64,
    /// States on which the arm braked (task time stood still).
    held_cycles: u64,
    /// Setpoints sent again because task time stood still (warm-up, braking).
    resent_setpoints: u64,
    lead_cycles: u32,
    runtime: bus::runtime::RuntimeReport,
    realtime: bus::node::Realtime,
    completed: bool,
}

#[derive(Debug, Serialize)]
struct InspectionReport {
    point: [f64; 2],
    nearest_m: f64,
}

#[derive(Debug, Serialize)]
struct StageReport {
    kind: &'static str,
    start_s: f64,
    duration_s: f64,
    end_structure: String,
}

impl Report {
    /// The report before the run: the plan's stages and inspection points,
    /// and the realtime settings applied to this thread now.
    fn new(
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
            realtime: bus::node::apply_realtime(config, 1, 80),
            lead_cycles: config.lead_cycles(),
            ..Default::default()
        }
    }
}

/// Runs the planner until the arm reports the run done or a signal arrives.
///
/// # Errors
/// Bad configuration, task or plan, a bus failure, or a peer running another config.
pub fn run(args: Args) -> anyhow::Result<()> {
    init_logging("planner");
    let config = args.common.load_config(&[])?;
    let task = TaskSpec::load(&args.task)?;
    let arm = Arm::new(config.links, config.link_length)?;
    let limits = config.velocity_limits();
    let plan = Plan::new(&task, arm, &limits, args.profile)?;
    let planned_ratio = plan.verify(&limits, 0.002)?;
    if let Some(found) = &plan.search {
        tracing::info!(
            stages = found.stages,
            checked = found.checked,
            queued = found.queued,
            "stages found by search"
        );
    }
    let end_s = args.duration.unwrap_or(plan.duration_s());
    if !end_s.is_finite() {
        bail!("task {} repeats forever: give --duration", task.name);
    }
    let config_hash = config.stack_hash();
    let task_hash = config::fnv1a(task.canonical_toml().as_bytes());
    let dt = config.period_s();
    let ns = bus::Namespace::of(&config);

    let node = ns.create_node("planner")?;
    let state = bus::open::state_inlet(&node, &ns)?;
    let setpoint = bus::open::setpoint_outlet(&node, &ns)?;
    let tracking = bus::open::tracking_outlet(&node, &ns)?;
    let mut runtime = RuntimeBuilder::new("planner", &config).create()?;
    tracing::info!(task = %task.name, stages = plan.stages.len(), planned_s = plan.motion_s, namespace = %ns, "planner up");

    let n = arm.links();
    let report = Report::new(&task.name, args.profile, &plan, planned_ratio, &config);
    // The floor copies its input forward: this sample, with the state's first joints.
    let floor_sample = plan.sample(0.0)?;
    let mut stage = PlannerStage {
        state: &state,
        setpoint: &setpoint,
        tracking: &tracking,
        plan: &plan,
        arm,
        task_name: &task.name,
        config_hash,
        task_hash,
        dt,
        end_s,
        floor: args.floor,
        floor_sample,
        joints: vec![0.0; n],
        sum_sq: 0.0,
        hist: bus::stats::latency_histogram(),
        sent_done: false,
        lead_cycles: config.lead_cycles(),
        last_run_cycle: None,
        next_emit: -1,
        held_states: 0,
        resend_every: u64::from(config.deadline_cycles().max(1)),
        report,
    };
    let result = runtime.run(&mut stage, &[&state], None);
    let report = stage.into_report(runtime.report());
    finish(args.common.report.as_deref(), &report, result.err())
}

/// The planner's per-wake step: the newest valid state in, one setpoint out.
struct PlannerStage<'a> {
    state: &'a SliceInlet<StateHeader>,
    setpoint: &'a SetpointOutlet,
    /// What the report sums up, per state, for observers.
    tracking: &'a StructOutlet<TrackingMsg>,
    plan: &'a Plan,
    arm: Arm,
    task_name: &'a str,
    config_hash: u64,
    task_hash: u64,
    dt: f64,
    end_s: f64,
    /// This is the bench's copy-forward floor (`--floor`): it sends
    /// `floor_sample` with the state's first two joints as the tip, tracks
    /// nothing, and refuses a state without `state_flags::FLOOR`.
    floor: bool,
    /// The floor's setpoint: the plan at t = 0 (only the position changes).
    floor_sample: crate::PlanSample,
    joints: Vec<f64>,
    sum_sq: f64,
    hist: bus::stats::Histogram<u64>,
    sent_done: bool,
    /// Setpoints go out this many task cycles ahead (the config's `lead_ms`).
    lead_cycles: u32,
    /// Task cycle of the last state handled.
    last_run_cycle: Option<i64>,
    /// The next task cycle not yet sent.
    next_emit: i64,
    /// States in a row on which task time stood still.
    held_states: u64,
    /// While it stands still, the window goes out again every this many states.
    resend_every: u64,
    report: Report,
}

impl Stage for PlannerStage<'_> {
    /// Run without a timer, a wake is always an input.
    fn process(&mut self, _: Wake) -> anyhow::Result<Flow> {
        let n = self.joints.len();
        let mut superseded = 0;
        let mut mismatch = None;
        let mut latest = None;
        let joints = &mut self.joints;
        let bad = &mut self.report.bad_states;
        self.state.drain(|h, payload| {
            if h.config_hash != self.config_hash || h.links as usize != n {
                mismatch = Some(format!(
                    "config mismatch: arm_sim runs stack hash {:016x} with {} links, planner {:016x} with {n}",
                    h.config_hash, h.links, self.config_hash
                ));
                return;
            }
            if h.task_hash != self.task_hash {
                mismatch = Some(format!(
                    "task mismatch: arm_sim started from another task than '{}' (hash {:016x} vs {:016x})",
                    self.task_name, h.task_hash, self.task_hash
                ));
                return;
            }
            if payload.len() != 2 * n || !payload.iter().all(|v| v.is_finite()) {
                *bad += 1;
                return;
            }
            superseded += u64::from(latest.is_some());
            joints.copy_from_slice(&payload[..n]);
            latest = Some(*h);
        });
        if let Some(m) = mismatch {
            anyhow::bail!(m);
        }
        self.report.superseded_states += superseded;
        let Some(h) = latest else {
            return Ok(Flow::Continue);
        };
        if self.floor && h.flags & state_flags::FLOOR == 0 {
            anyhow::bail!("the floor planner refuses to run beside a non-floor arm_sim");
        }
        if h.phase == phase::DONE {
            return Ok(Flow::Stop);
        }
        self.step(&h)?;
        Ok(Flow::Continue)
    }
}

impl PlannerStage<'_> {
    /// The report after the run: with the runtime's report, the RMS tip
    /// error and the compute-time percentiles.
    fn into_report(self, runtime: &bus::runtime::RuntimeReport) -> Report {
        let mut report = self.report;
        report.runtime = runtime.clone();
        if report.tracked_cycles > 0 {
            report.rms_tip_error_m = (self.sum_sq / report.tracked_cycles as f64).sqrt();
        }
        report.compute_ns = bus::stats::Percentiles::of(&self.hist);
        report
    }

    /// Tracks the state's tip against the plan, and sends the setpoints up to
    /// task cycle r + lead_cycles. Task time comes from the clock (`run_cycle`),
    /// which holds it while the arm brakes; then the window goes out again.
    fn step(&mut self, h: &StateHeader) -> anyhow::Result<()> {
        let dt = self.dt;
        let now_s = h.run_cycle as f64 * dt;
        let report = &mut self.report;
        if h.run_cycle >= 0 && !self.sent_done && !self.floor {
            let tip = self.arm.tip(&self.joints);
            for i in &mut report.inspection {
                let d = (tip - nalgebra::Vector2::new(i.point[0], i.point[1])).norm();
                i.nearest_m = i.nearest_m.min(d);
            }
            if let Ok(planned) = self.plan.sample(now_s) {
                let err = (tip - planned.position).norm();
                report.tracked_cycles += 1;
                if report
                    .last_tracked_run_cycle
                    .is_none_or(|l| h.run_cycle > l)
                {
                    report.tracked_task_cycles += 1;
                    report.last_tracked_run_cycle = Some(h.run_cycle);
                }
                report.max_tip_error_m = report.max_tip_error_m.max(err);
                report.final_tip_error_m = err;
                self.sum_sq += err * err;
                let undisturbed = h.cycles_since_disturbance >= bus::messages::SETTLE_CYCLES;
                if undisturbed {
                    report.undisturbed_cycles += 1;
                    report.max_tip_error_undisturbed_m =
                        report.max_tip_error_undisturbed_m.max(err);
                }
                // Off the loop, for observers: a failed send is counted, not fatal.
                let sent = self.tracking.send(TrackingMsg {
                    cycle: h.cycle,
                    run_cycle: h.run_cycle,
                    tip: [tip.x, tip.y],
                    target: [planned.position.x, planned.position.y],
                    error_m: err,
                    state_ns: h.stamps.state_ns,
                    stage: planned.stage as u32,
                    undisturbed: u32::from(undisturbed),
                });
                report.tracking_send_errors += u64::from(sent.is_err());
            }
        }
        let braking = h.flags & state_flags::BRAKING != 0;
        report.held_cycles += u64::from(braking && h.run_cycle >= 0);
        let r = h.run_cycle.max(-1);
        let last = r + i64::from(self.lead_cycles);
        // Task time stood still (or this planner is new): whoever needs the
        // window may have missed it (an IK that just started), so all of it
        // goes out again, every `deadline_cycles` states: each state would
        // multiply the traffic by the window just when a machine is behind.
        let advanced = self.last_run_cycle.is_some_and(|p| r > p);
        self.held_states = if advanced { 0 } else { self.held_states + 1 };
        let resend = self.last_run_cycle.is_none()
            || (!advanced && (self.held_states - 1).is_multiple_of(self.resend_every));
        let first = if resend {
            report.resent_setpoints += (r..self.next_emit.min(last + 1)).count() as u64;
            r
        } else {
            self.next_emit.max(r)
        };
        for run_cycle in first..=last {
            let cycle = h.cycle + (run_cycle - r) as u64;
            self.send(h, cycle, run_cycle, run_cycle < self.next_emit)?;
        }
        self.last_run_cycle = Some(r);
        self.next_emit = self.next_emit.max(last + 1);
        Ok(())
    }

    /// Sends the setpoint of task cycle `run_cycle`: the plan at
    /// (run_cycle + 1)·dt, or the warm-up hold at t = 0 for −1; `repeat`
    /// when it went out before (`flags::REPEAT`).
    fn send(
        &mut self,
        h: &StateHeader,
        cycle: u64,
        run_cycle: i64,
        repeat: bool,
    ) -> anyhow::Result<()> {
        let started = now_ns();
        let (dt, end_s) = (self.dt, self.end_s);
        let next_s = if run_cycle < 0 {
            0.0
        } else {
            (run_cycle + 1) as f64 * dt
        };
        let done = next_s > end_s;
        let sample = if self.floor {
            crate::PlanSample {
                position: nalgebra::Vector2::new(self.joints[0], self.joints[1]),
                ..self.floor_sample
            }
        } else {
            self.plan
                .sample(next_s.min(end_s))
                .map_err(|e| anyhow::anyhow!("plan sample at t = {next_s:.3} s: {e}"))?
        };
        let hold = run_cycle < 0 || done;
        let v = |x: f64| if hold { 0.0 } else { x };
        let s = sample.structure;
        let msg = SetpointMsg {
            cycle,
            since_cycle: cycle,
            run_cycle,
            config_hash: self.config_hash,
            stamps: Stamps {
                state_ns: h.stamps.state_ns,
                planner_ns: now_ns(),
                ..Stamps::default()
            },
            flags: flags::HAS_SHAPE
                | if done { flags::DONE } else { 0 }
                | if repeat { flags::REPEAT } else { 0 },
            stage: sample.stage as u32,
            position: [sample.position.x, sample.position.y],
            velocity: [v(sample.velocity.x), v(sample.velocity.y)],
            acceleration: [v(sample.acceleration.x), v(sample.acceleration.y)],
            arc_links: s.arc_links() as u32,
            line_links: s.line_links() as u32,
            order: u32::from(s.order() == Order::LineFirst),
            mirrored: u32::from(s.mirrored()),
            line: [
                sample.params.line_angle,
                v(sample.rates.line_angle),
                v(sample.accelerations.line_angle),
            ],
            bend: [
                sample.params.bend,
                v(sample.rates.bend),
                v(sample.accelerations.bend),
            ],
            compute_ns: now_ns().saturating_sub(started),
        };
        let _ = self.hist.record(msg.compute_ns.max(1));
        self.setpoint.send(msg)?;
        if done && !self.sent_done {
            tracing::info!(t = next_s, "task complete, sent done");
            self.sent_done = true;
            // The planner reached the end it was given: the task's, or --duration's.
            self.report.completed = true;
        }
        Ok(())
    }
}
