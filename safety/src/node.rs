//! The safety process: wakes on each joint reference (and on each arm state, to
//! brake in step with the clock when references stop) and publishes the command.

use bus::iceoryx2::prelude::*;
use bus::messages::{flags, CommandHeader, Stamps};
use bus::node::{deadline, finish, init_logging, progression, waitset, CommonArgs};
use bus::time::now_ns;
use bus::topics;
use kinematics::polygon::max_extension_rate;
use kinematics::Arm;
use serde::Serialize;

use crate::filter::{FilterSettings, Outcome, SafetyFilter};

/// `safety` + the common arguments.
#[derive(Debug, clap::Parser)]
#[command(
    name = "safety",
    about = "polyarm safety filter: joint reference → safe velocity command"
)]
pub struct Args {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Task whose obstacles get barrier rows (the one `arm_sim` runs; checked).
    #[arg(long)]
    pub task: Option<String>,
}

#[derive(Debug, Default, Serialize)]
struct Report {
    cycles: u64,
    fast_path_cycles: u64,
    /// Cycles the filter changed the command (a row bound), and of those, the
    /// ones solved exactly by the active-set loop without Clarabel.
    qp_active_cycles: u64,
    active_set_cycles: u64,
    fallback_cycles: u64,
    bad_input_cycles: u64,
    /// Cycles braked for lack of a fresh valid reference, and how many episodes.
    stale_cycles: u64,
    stale_stops: u64,
    filter_time_ns: bus::stats::Percentiles,
    /// α̇_max of the arc P_n from the corrected eqs 30–31, and which joint sets it:
    /// "joint 1" (eq 30) or "joints 2..n" (eq 31).
    alpha_rate_max_per_s: f64,
    alpha_rate_bound_by: &'static str,
    /// Which rows turned the fast path down, in cycles.
    fast_path_misses: crate::filter::FastPathMisses,
    realtime: bus::node::Realtime,
}

/// Runs the filter until the task is done or a signal arrives.
///
/// # Errors
/// Bad configuration, a bus failure (e.g. a second safety on the command topic),
/// or a peer running another config.
pub fn run(args: Args) -> anyhow::Result<()> {
    init_logging("safety");
    let config = args.common.load_config(&[])?;
    let arm = Arm::new(config.links, config.link_length)?;
    let n = arm.links();
    let dt = config.period_s();
    let config_hash = config.stack_hash();
    let ns = config.namespace.clone();
    let vmax = config.velocity_limits();
    let amax = config.acceleration_limits();
    let gain = config.safety.feedback_gain;
    let (obstacles, task_hash) = match &args.task {
        Some(t) => {
            let task = planner::TaskSpec::load(t)?;
            let plan = planner::Plan::new(&task, arm, &vmax, None)?;
            (plan.obstacles, Some(task.hash()))
        }
        None => (Vec::new(), None),
    };
    if task_hash.is_none() {
        tracing::warn!("no --task given: no obstacle barrier rows (give the task arm_sim runs)");
    }
    let (qmin, qmax) = config.position_limits()?;
    let mut filter = SafetyFilter::new(
        &vmax,
        &amax,
        FilterSettings {
            singular_sigma: config.safety.singular_sigma,
            max_tip_speed: config.safety.max_tip_speed.unwrap_or(f64::INFINITY),
            // Without obstacles the QP carries no barrier rows at all.
            barrier_rows: if obstacles.is_empty() {
                0
            } else {
                config.safety.barrier_rows
            },
            active_set: config.safety.active_set,
            ..FilterSettings::new(dt, config.safety.tip_weight)
        },
    )?
    .with_position_limits(&qmin, &qmax, config.limits.position_margin)?;

    let mut barriers = crate::barrier::Barriers::new(&arm, &config.safety);

    let node = topics::create_node("safety", &ns)?;
    let references = topics::reference_inlet(&node, &ns)?;
    let state = topics::state_inlet(&node, &ns)?;
    let command = topics::command_outlet(&node, &ns, n)?;
    let ws = waitset("safety")?;
    let ref_guard = ws
        .attach_deadline(&references.listener, deadline(&config))
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
    // Held, not read: the attachment wakes this process on every state.
    let _state_guard = ws
        .attach_notification(&state.listener)
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
    tracing::info!(namespace = %ns, "safety up");

    let (mut q, mut qd_arm) = (vec![0.0; n], vec![0.0; n]);
    let mut history = crate::history::StateHistory::new(n, topics::BUFFER);
    let (mut q_ref, mut qd_ref, mut qdd_ref) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let (mut jx, mut jy) = (vec![0.0; n], vec![0.0; n]);
    let (mut nominal, mut out) = (vec![0.0; n], vec![0.0; n]);
    let mut state_cycle: Option<u64> = None;
    let mut state_stamp = 0u64;
    let mut last_ref_cycle: Option<u64> = None;
    let mut stale = false;
    let mut fallback_episode = false;
    let mut hist = bus::stats::latency_histogram();
    // Eq 30 (corrected) bounds α̇ by joint 1, eq 31 by the slowest of joints 2..n.
    let inner = vmax[1..].iter().copied().fold(f64::INFINITY, f64::min);
    let by_first = max_extension_rate(n, vmax[0], f64::INFINITY);
    let by_inner = max_extension_rate(n, f64::INFINITY, inner);
    let alpha_bound = if by_first <= by_inner {
        (by_first, "joint 1")
    } else {
        (by_inner, "joints 2..n")
    };
    let mut report = Report {
        alpha_rate_max_per_s: alpha_bound.0,
        alpha_rate_bound_by: alpha_bound.1,
        ..Default::default()
    };
    let mut failure: Option<anyhow::Error> = None;
    let deadline_cycles = u64::from(config.deadline_cycles);

    let send = |out: &[f64],
                cycle: u64,
                run_cycle: i64,
                stamps: Stamps,
                cmd_flags: u32,
                compute_ns: u64| {
        command.send(n, |p| {
            p.copy_from_slice(out);
            CommandHeader {
                cycle,
                run_cycle,
                config_hash,
                stamps,
                links: n as u32,
                flags: cmd_flags,
                compute_ns,
            }
        })
    };
    let mut waiter = bus::wait::Waiter::new(&config);
    report.realtime = bus::node::apply_realtime(&config, 1, 80);
    let floor = config.node.floor;
    let result = waiter.run(&ws, |id| {
        // States first, on every wake: the reference of cycle c must meet the
        // state of cycle c, even when both events arrive in one wake-up.
        {
            let mut latest = None;
            state.drain(|h, payload| {
                if payload.len() == 2 * n {
                    q.copy_from_slice(&payload[..n]);
                    qd_arm.copy_from_slice(&payload[n..]);
                    history.push(h.cycle, &payload[..n], &payload[n..]);
                }
                latest = Some(*h);
            });
            if let Some(h) = latest {
                if h.config_hash != config_hash {
                    failure = Some(anyhow::anyhow!(
                        "config mismatch: arm_sim runs stack hash {:016x}, safety {:016x}",
                        h.config_hash,
                        config_hash
                    ));
                    return CallbackProgression::Stop;
                }
                if task_hash.is_some_and(|t| t != h.task_hash) {
                    failure = Some(anyhow::anyhow!(
                        "task mismatch: safety has the obstacles of another task than arm_sim's"
                    ));
                    return CallbackProgression::Stop;
                }
                if h.phase == bus::messages::phase::DONE {
                    return CallbackProgression::Stop;
                }
                state_cycle = Some(h.cycle);
                state_stamp = h.stamps.state_ns;
                // Brake in step with the clock when the reference has gone stale.
                let fresh = last_ref_cycle.is_some_and(|c| c + deadline_cycles >= h.cycle);
                if !fresh {
                    if !stale && last_ref_cycle.is_some() {
                        tracing::warn!(
                            cycle = h.cycle,
                            "no fresh joint reference: braking to rest"
                        );
                        report.stale_stops += 1;
                    }
                    stale = last_ref_cycle.is_some() || stale;
                    filter.brake_into(&q, &qd_arm, &mut out);
                    report.stale_cycles += u64::from(last_ref_cycle.is_some());
                    let stamps = Stamps {
                        state_ns: state_stamp,
                        safety_ns: now_ns(),
                        ..Stamps::default()
                    };
                    if let Err(e) = send(&out, h.cycle, h.run_cycle, stamps, flags::STALE, 0) {
                        failure = Some(e.into());
                        return CallbackProgression::Stop;
                    }
                }
            }
        }
        if id.has_missed_deadline(&ref_guard) {
            return CallbackProgression::Continue;
        }
        let mut stop = false;
        references.drain(|h, payload| {
            if stop {
                return;
            }
            let valid = h.config_hash == config_hash
                && h.links as usize == n
                && payload.len() == 3 * n
                && payload.iter().all(|v| v.is_finite())
                && last_ref_cycle.is_none_or(|c| h.cycle >= c);
            if !valid {
                report.bad_input_cycles += 1;
                tracing::debug!(
                    cycle = h.cycle,
                    "dropped invalid reference (NaN, wrong n, config or seq going backwards)"
                );
                return;
            }
            if state_cycle.is_none() {
                return;
            }
            q_ref.copy_from_slice(&payload[..n]);
            qd_ref.copy_from_slice(&payload[n..2 * n]);
            qdd_ref.copy_from_slice(&payload[2 * n..]);
            if stale {
                tracing::info!(cycle = h.cycle, "fresh joint reference again: resuming");
                stale = false;
            }
            last_ref_cycle = Some(h.cycle);
            let started = now_ns();
            // The state this reference was computed from; the newest if it is gone.
            let (q, qd_arm) = history.get(h.cycle).unwrap_or((&q, &qd_arm));
            // Mean velocity over the coming cycle, plus a fraction `gain` of the error
            // that will be left at its end: u = (1 − g)·q̄̇ + g·(q_ref − q)/dt.
            for i in 0..n {
                let mean = qd_ref[i] - 0.5 * qdd_ref[i] * dt;
                nominal[i] = (1.0 - gain) * mean + gain * (q_ref[i] - q[i]) / dt;
            }
            let outcome = if floor {
                // The floor copies its input forward: q̇_ref, unfiltered.
                out.copy_from_slice(&qd_ref);
                Outcome::FastPath
            } else {
                arm.jacobian_into(q, &mut jx, &mut jy);
                barriers.fill(q, &obstacles, &mut filter);
                filter.filter_into(&nominal, &jx, &jy, q, qd_arm, &mut out)
            };
            let mut cmd_flags = h.flags & flags::DONE;
            match outcome {
                Outcome::FastPath => {
                    report.fast_path_cycles += 1;
                    fallback_episode = false;
                }
                Outcome::Qp | Outcome::ActiveSet => {
                    report.qp_active_cycles += 1;
                    report.active_set_cycles += u64::from(outcome == Outcome::ActiveSet);
                    cmd_flags |= flags::QP_ACTIVE;
                    fallback_episode = false;
                }
                Outcome::Fallback(status) => {
                    report.fallback_cycles += 1;
                    cmd_flags |= flags::FALLBACK;
                    if !fallback_episode {
                        tracing::warn!(
                            cycle = h.cycle,
                            ?status,
                            "QP failed: braking inside the limits"
                        );
                        fallback_episode = true;
                    }
                }
                Outcome::BadInput => {
                    report.bad_input_cycles += 1;
                    cmd_flags |= flags::FALLBACK;
                }
            }
            let compute_ns = now_ns().saturating_sub(started);
            let _ = hist.record(compute_ns.max(1));
            let mut stamps = h.stamps;
            stamps.safety_ns = now_ns();
            if let Err(e) = send(&out, h.cycle, h.run_cycle, stamps, cmd_flags, compute_ns) {
                failure = Some(e.into());
                stop = true;
                return;
            }
            report.cycles += 1;
            if h.flags & flags::DONE != 0 {
                stop = true;
            }
        });
        progression(stop)
    });
    report.filter_time_ns = bus::stats::Percentiles::of(&hist);
    report.fast_path_misses = filter.fast_path_misses();
    finish(args.common.report.as_deref(), &report, failure, result)
}
