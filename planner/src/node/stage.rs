//! The planner's per-state work: the newest valid state in, the tip tracked
//! against the plan, and the setpoints up to `lead_cycles` ahead out.

use bus::messages::{flags, phase, state_flags, SetpointMsg, Stamps, StateHeader, TrackingMsg};
use bus::node::InputGuard;
use bus::ports::{SetpointOutlet, SliceInlet, StructOutlet};
use bus::runtime::{Flow, Stage, Wake};
use bus::time::now_ns;
use config::StackConfig;
use kinematics::{Arm, Order};

use super::report::Report;
use super::{Planned, Setpoints};

/// The planner's ports as its stage borrows them.
pub(super) type Ports<'a> = (
    &'a SliceInlet<StateHeader>,
    &'a SetpointOutlet,
    &'a StructOutlet<TrackingMsg>,
);

/// The planner's per-wake step: the newest valid state in, one setpoint out.
pub(super) struct PlannerStage<'a, S: Setpoints> {
    state: &'a SliceInlet<StateHeader>,
    setpoint: &'a SetpointOutlet,
    /// What the report sums up, per state, for observers.
    tracking: &'a StructOutlet<TrackingMsg>,
    /// Where the setpoints come from: the plan, or the bench's floor.
    source: S,
    arm: Arm,
    guard: InputGuard,
    dt: f64,
    end_s: f64,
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

impl<S: Setpoints> Stage for PlannerStage<'_, S> {
    /// Run without a timer, a wake is always an input.
    fn process(&mut self, _: Wake) -> anyhow::Result<Flow> {
        let n = self.joints.len();
        let mut superseded = 0;
        let mut mismatch = None;
        let mut latest = None;
        let (guard, joints, bad) = (&self.guard, &mut self.joints, &mut self.report.bad_states);
        self.state
            .drain(|h, payload| match guard.state(h, payload) {
                Ok(true) => {
                    superseded += u64::from(latest.is_some());
                    joints.copy_from_slice(&payload[..n]);
                    latest = Some(*h);
                }
                Ok(false) => *bad += 1,
                Err(e) => mismatch = Some(e),
            });
        if let Some(e) = mismatch {
            return Err(e.into());
        }
        self.report.superseded_states += superseded;
        let Some(h) = latest else {
            return Ok(Flow::Continue);
        };
        if h.phase == phase::DONE {
            return Ok(Flow::Stop);
        }
        self.step(&h)?;
        Ok(Flow::Continue)
    }
}

impl<'a, S: Setpoints> PlannerStage<'a, S> {
    /// The stage on its ports (state in; setpoint and tracking out).
    pub(super) fn new(
        (state, setpoint, tracking): Ports<'a>,
        source: S,
        planned: Planned,
        config: &StackConfig,
    ) -> Self {
        PlannerStage {
            state,
            setpoint,
            tracking,
            source,
            arm: planned.arm,
            guard: planned.guard,
            dt: config.period_s(),
            end_s: planned.end_s,
            joints: vec![0.0; planned.arm.links()],
            sum_sq: 0.0,
            hist: bus::stats::latency_histogram(),
            sent_done: false,
            lead_cycles: config.lead_cycles(),
            last_run_cycle: None,
            next_emit: -1,
            held_states: 0,
            resend_every: u64::from(config.deadline_cycles().max(1)),
            report: planned.report,
        }
    }

    /// The report after the run: with the RMS tip error and the
    /// compute-time percentiles.
    pub(super) fn into_report(self) -> Report {
        let mut report = self.report;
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
        let tracked = self
            .source
            .tracked()
            .filter(|_| h.run_cycle >= 0 && !self.sent_done);
        if let Some(plan) = tracked {
            let tip = self.arm.tip(&self.joints);
            for i in &mut report.inspection {
                let d = (tip - nalgebra::Vector2::new(i.point[0], i.point[1])).norm();
                i.nearest_m = i.nearest_m.min(d);
            }
            if let Ok(planned) = plan.sample(now_s) {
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
        let sample = self
            .source
            .at(next_s.min(end_s), &self.joints)
            .map_err(|e| anyhow::anyhow!("plan sample at t = {next_s:.3} s: {e}"))?;
        let hold = run_cycle < 0 || done;
        let v = |x: f64| if hold { 0.0 } else { x };
        let s = sample.structure;
        let msg = SetpointMsg {
            cycle,
            since_cycle: cycle,
            run_cycle,
            config_hash: self.guard.config_hash(),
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
