//! The planner process: wakes on each arm state and publishes the next setpoint.

use std::time::Duration;

use anyhow::bail;
use bus::iceoryx2::prelude::*;
use bus::messages::{flags, phase, SetpointMsg, Stamps};
use bus::node::{deadline, finish, init_logging, progression, waitset, CommonArgs};
use bus::time::now_ns;
use bus::topics;
use kinematics::{Arm, Order};
use serde::Serialize;

use crate::plan::Plan;
use crate::task::{ProfileName, TaskSpec};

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
}

#[derive(Debug, Default, Serialize)]
struct Report {
    task: String,
    profile: Option<ProfileName>,
    planned_s: f64,
    stages: Vec<StageReport>,
    /// Largest planned |q̇_i| / limit, from sampling the plan.
    planned_max_joint_speed_ratio: f64,
    tracked_cycles: u64,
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
    let task_hash = task.hash();
    let dt = config.period_s();
    let ns = config.namespace.clone();
    let settle_cycles = bus::messages::SETTLE_CYCLES;

    let node = topics::create_node("planner", &ns)?;
    let state = topics::state_inlet(&node, &ns)?;
    let setpoint = topics::setpoint_outlet(&node, &ns)?;
    let ws = waitset("planner")?;
    let guard = ws
        .attach_deadline(
            &state.listener,
            deadline(&config).max(Duration::from_millis(500)),
        )
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
    tracing::info!(task = %task.name, stages = plan.stages.len(), planned_s = plan.motion_s, namespace = %ns, "planner up");

    let n = arm.links();
    let mut joints = vec![0.0; n];
    let mut report = Report {
        task: task.name.clone(),
        profile: args.profile,
        planned_s: plan.motion_s,
        planned_max_joint_speed_ratio: planned_ratio,
        search: plan.search.clone(),
        inspection: plan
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
        ..Default::default()
    };
    let mut sum_sq = 0.0;
    let mut hist = bus::stats::latency_histogram();
    let mut waiter = bus::wait::Waiter::new(&config);
    report.realtime = bus::node::apply_realtime(&config, 1, 80);
    let floor = config.node.floor;
    // The floor copies its input forward: this sample, with the state's first joints.
    let floor_sample = plan.sample(0.0)?;
    let mut failure: Option<anyhow::Error> = None;
    let mut finished = false;
    let mut sent_done = false;

    let result = waiter.run(&ws, |id| {
        if id.has_missed_deadline(&guard) {
            if sent_done {
                finished = true;
                return CallbackProgression::Stop;
            }
            tracing::debug!("no arm state within the deadline");
            return CallbackProgression::Continue;
        }
        if !id.has_event_from(&guard) {
            return CallbackProgression::Continue;
        }
        let mut stop = false;
        state.drain(|h, payload| {
            if stop {
                return;
            }
            if payload.len() >= n {
                joints.copy_from_slice(&payload[..n]);
            }
            if h.config_hash != config_hash || h.links as usize != n {
                failure = Some(anyhow::anyhow!(
                    "config mismatch: arm_sim runs stack hash {:016x} with {} links, planner {:016x} with {n}",
                    h.config_hash, h.links, config_hash
                ));
                stop = true;
                return;
            }
            if h.task_hash != task_hash {
                failure = Some(anyhow::anyhow!(
                    "task mismatch: arm_sim started from another task than '{}' (hash {:016x} vs {:016x})",
                    task.name, h.task_hash, task_hash
                ));
                stop = true;
                return;
            }
            if h.phase == phase::DONE {
                finished = true;
                stop = true;
                return;
            }
            let started = now_ns();
            let now_s = h.run_cycle as f64 * dt;
            if h.run_cycle >= 0 && !sent_done && !floor {
                let tip = arm.tip(&joints);
                for i in &mut report.inspection {
                    let d = (tip - nalgebra::Vector2::new(i.point[0], i.point[1])).norm();
                    i.nearest_m = i.nearest_m.min(d);
                }
                if let Ok(planned) = plan.sample(now_s) {
                    let err = (tip - planned.position).norm();
                    report.tracked_cycles += 1;
                    report.max_tip_error_m = report.max_tip_error_m.max(err);
                    report.final_tip_error_m = err;
                    sum_sq += err * err;
                    if h.cycles_since_disturbance >= settle_cycles {
                        report.undisturbed_cycles += 1;
                        report.max_tip_error_undisturbed_m = report.max_tip_error_undisturbed_m.max(err);
                    }
                }
            }
            let next_s = if h.run_cycle < 0 { 0.0 } else { now_s + dt };
            let done = next_s > end_s;
            let planned = if floor {
                Ok(crate::PlanSample {
                    position: nalgebra::Vector2::new(joints[0], joints[1]),
                    ..floor_sample
                })
            } else {
                plan.sample(next_s.min(end_s))
            };
            let sample = match planned {
                Ok(s) => s,
                Err(e) => {
                    failure = Some(anyhow::anyhow!("plan sample at t = {next_s:.3} s: {e}"));
                    stop = true;
                    return;
                }
            };
            let hold = h.run_cycle < 0 || done;
            let v = |x: f64| if hold { 0.0 } else { x };
            let s = sample.structure;
            let msg = SetpointMsg {
                cycle: h.cycle,
                run_cycle: h.run_cycle,
                config_hash,
                stamps: Stamps { state_ns: h.stamps.state_ns, planner_ns: now_ns(), ..Stamps::default() },
                flags: flags::HAS_SHAPE | if done { flags::DONE } else { 0 },
                stage: sample.stage as u32,
                position: [sample.position.x, sample.position.y],
                velocity: [v(sample.velocity.x), v(sample.velocity.y)],
                acceleration: [v(sample.acceleration.x), v(sample.acceleration.y)],
                arc_links: s.arc_links() as u32,
                line_links: s.line_links() as u32,
                order: u32::from(s.order() == Order::LineFirst),
                mirrored: u32::from(s.mirrored()),
                line: [sample.params.line_angle, v(sample.rates.line_angle), v(sample.accelerations.line_angle)],
                bend: [sample.params.bend, v(sample.rates.bend), v(sample.accelerations.bend)],
                compute_ns: now_ns().saturating_sub(started),
            };
            let _ = hist.record(msg.compute_ns.max(1));
            if let Err(e) = setpoint.send(msg) {
                failure = Some(e.into());
                stop = true;
                return;
            }
            if done && !sent_done {
                tracing::info!(t = next_s, "task complete, sent done");
                sent_done = true;
                // The planner reached the end it was given: the task's, or --duration's.
                report.completed = true;
            }
        });
        progression(stop)
    });
    if report.tracked_cycles > 0 {
        report.rms_tip_error_m = (sum_sq / report.tracked_cycles as f64).sqrt();
    }
    report.compute_ns = bus::stats::Percentiles::of(&hist);
    finish(args.common.report.as_deref(), &report, failure, result)
}
