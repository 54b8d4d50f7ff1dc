//! The clock's state between wake-ups and its step: take the commands that
//! came back, choose what the arm does this tick (pipeline command, hold, or
//! brake), check it, integrate, and publish the next state.

use anyhow::bail;
use bus::messages::{
    flags, phase, state_flags, CommandHeader, Stamps, StateHeader, TraceHeader, SETTLE_CYCLES,
};
use bus::ports::{SliceInlet, SliceOutlet};
use bus::time::now_ns;
use bus::timer::PeriodicTimer;
use kinematics::Arm;

use crate::clearance_monitor::ClearanceMonitor;
use crate::clock::{CycleBook, Returned};
use crate::monitor::LimitMonitor;
use crate::report::{Episode, Report, EPISODES_KEPT};
use crate::sim::{ArmDriver, SimArm};

/// Consecutive on-time commands from the whole pipeline that close the loop.
const WARMUP_CYCLES: u32 = 10;

/// At rest: every |q̇_i| at most this, rad/s. The controlled stop ends there,
/// and `polyarm chaos` judges "at rest" by it.
pub const REST_SPEED: f64 = 1e-9;

/// The clock's state between wake-ups.
pub(crate) struct Clock {
    pub(crate) n: usize,
    pub(crate) dt: f64,
    pub(crate) config_hash: u64,
    pub(crate) task_hash: u64,
    pub(crate) deadline_cycles: u64,
    pub(crate) vmax: Vec<f64>,
    /// a_i·dt: the largest velocity step a tick may command.
    pub(crate) amax_step: Vec<f64>,
    pub(crate) book: CycleBook,
    pub(crate) cycle: u64,
    pub(crate) run_start: Option<u64>,
    pub(crate) run_start_ns: u64,
    /// Task time in cycles: ticks since the loop closed that did not brake.
    pub(crate) task_cycle: i64,
    /// The newest well-formed command, q̇ per joint.
    pub(crate) newest_command: Vec<f64>,
    /// Pipeline cycle of the newest command.
    pub(crate) newest_cycle: Option<u64>,
    /// The newest state cycle any valid command answered (a brake too).
    pub(crate) answered_cycle: Option<u64>,
    /// With a lead and a hybrid wait, a state is published without waking
    /// anyone: `safety` polls for it, and the planner, which works ahead, is
    /// woken once the state's command is back (or at the next tick), so that
    /// its wake-up never competes with the sense→act path for a core.
    pub(crate) defer_notify: bool,
    pub(crate) notify_pending: bool,
    /// `lead_cycles`.
    pub(crate) lead: u32,
    /// The state the newest command's limit rows were built against.
    pub(crate) newest_state_cycle: u64,
    /// The newest command came through the whole pipeline (not a stale brake).
    pub(crate) newest_pipeline: bool,
    pub(crate) newest_flags: u32,
    /// The drive's mode: applying a command (and which state cycle it was
    /// built for), or braking.
    pub(crate) applied_for: Option<u64>,
    /// Ticks the applied command has been held past its own tick.
    pub(crate) hold_age: u64,
    pub(crate) consecutive: u32,
    pub(crate) timed_out: bool,
    /// This tick braked (own deadline, stale brake, controlled stop).
    pub(crate) braking: bool,
    /// This tick applied a pipeline command built for its own state: task
    /// time advanced (a hold or a brake keeps it still, so no task cycle is
    /// skipped and the planner's references stay in step).
    pub(crate) advanced: bool,
    pub(crate) prev_velocity: Vec<f64>,
    pub(crate) done: bool,
    pub(crate) report: Report,
    pub(crate) launch_ns: Option<u64>,
    pub(crate) since_disturbance: u32,
    /// The cycle whose command carried `done`: the run ends there.
    pub(crate) done_cycle: Option<u64>,
    pub(crate) arm: Arm,
    pub(crate) points: Vec<nalgebra::Vector2<f64>>,
    pub(crate) accelerations: Vec<f64>,
    /// The command this tick applied (pipeline command or brake).
    pub(crate) applied: Vec<f64>,
    /// End-to-end latency of the newest command, ns.
    pub(crate) newest_e2e_ns: u64,
    /// The scalars of the last tick's trace, sent after the state is out.
    pub(crate) pending_row: Option<PendingRow>,
    /// When the newest state was published, ns.
    pub(crate) last_state_ns: u64,
    /// Largest |q̈_i| / q̈_max,i of the last tick.
    pub(crate) accel_ratio: f64,
    /// Largest |q̇_i| / q̇_max,i of the last tick.
    pub(crate) speed_ratio: f64,
    pub(crate) monitor: LimitMonitor,
    /// Every link against every obstacle segment and every other link, each tick.
    pub(crate) clearance: ClearanceMonitor,
    /// The running disturbance episode: its first braking cycle and time.
    pub(crate) episode: Option<(u64, u64)>,
    /// A termination request came at this time: brake to rest, then exit.
    pub(crate) stop_requested_ns: Option<u64>,
    pub(crate) rest_bound_s: f64,
    pub(crate) floor: bool,
}

/// What a trace needs from the tick besides the arm's own state.
pub(crate) struct PendingRow {
    t: f64,
    clearance: f64,
    self_clearance: f64,
    end_to_end_ns: u64,
    command_age: u64,
}

impl Clock {
    /// Books and keeps every pending command (arrival = now). Malformed ones
    /// are dropped and counted; they never become the newest.
    pub(crate) fn take_commands(
        &mut self,
        commands: &SliceInlet<CommandHeader>,
        polled: bool,
    ) -> anyhow::Result<()> {
        let arrival = now_ns();
        let mut mismatch = None;
        let drain = if polled {
            SliceInlet::drain_queue
        } else {
            SliceInlet::drain
        };
        drain(commands, |h: &CommandHeader, payload: &[f64]| {
            if h.config_hash != self.config_hash {
                mismatch = Some(h.config_hash);
                return;
            }
            let well_formed = payload.len() == self.n
                && h.links as usize == self.n
                && payload.iter().all(|v| v.is_finite())
                && h.state_cycle <= self.cycle
                && h.cycle <= self.cycle;
            if !well_formed {
                self.report.bad_commands += 1;
                return;
            }
            let pipeline = h.flags & flags::STALE == 0;
            self.answered_cycle = Some(self.answered_cycle.map_or(h.cycle, |a| a.max(h.cycle)));
            if self.newest_cycle.is_none() || h.state_cycle >= self.newest_state_cycle {
                self.newest_command.copy_from_slice(payload);
                self.newest_cycle = Some(h.cycle);
                self.newest_state_cycle = h.state_cycle;
                self.newest_pipeline = pipeline;
                self.newest_flags = h.flags;
                self.newest_e2e_ns = if pipeline {
                    arrival.saturating_sub(h.stamps.state_ns)
                } else {
                    0
                };
            }
            if self.run_start.is_some() && pipeline {
                self.book.returned(
                    &Returned {
                        cycle: h.cycle,
                        since: h.since_cycle,
                        state_ns: h.stamps.state_ns,
                        lead_state_ns: h.stamps.lead_state_ns,
                        planner_ns: h.stamps.planner_ns,
                        ik_ns: h.stamps.ik_ns,
                        safety_ns: h.stamps.safety_ns,
                        arrival_ns: arrival,
                    },
                    self.cycle,
                );
                if h.flags & flags::DONE != 0 && !self.done {
                    self.done = true;
                    self.done_cycle = Some(h.cycle);
                }
            }
        });
        if let Some(theirs) = mismatch {
            bail!(
                "config mismatch: safety runs stack hash {theirs:016x}, arm_sim {:016x}",
                self.config_hash
            );
        }
        Ok(())
    }

    pub(crate) fn at_rest(&self, sim: &SimArm) -> bool {
        sim.velocities().iter().all(|v| v.abs() <= REST_SPEED)
    }

    /// One period as a drive runs it (see `kinematics::drive`): the command
    /// built for this very state is applied, unless it is the brake; without
    /// one, the applied command is held for at most H (`deadline_cycles`)
    /// ticks, then the drive brakes until a command for its present state
    /// comes. Each tick is checked, integrated and the cycle advanced.
    pub(crate) fn tick(&mut self, sim: &mut SimArm) {
        let n = self.n;
        let for_now = self.newest_cycle.is_some() && self.newest_state_cycle == self.cycle;
        // Disturbed: the command was not there on time, or a limit, a fallback or a
        // stale brake changed it. Only undisturbed cycles measure the method itself.
        let on_time = self.newest_pipeline && self.newest_cycle == Some(self.cycle);
        let unfiltered = self.newest_flags
            & (flags::QP_ACTIVE | flags::FALLBACK | flags::STALE | flags::BRAKE)
            == 0;
        let on_time_unfiltered = on_time && unfiltered;
        self.since_disturbance = if on_time_unfiltered {
            self.since_disturbance.saturating_add(1)
        } else {
            0
        };
        let Some(start) = self.run_start else {
            // Warm-up: hold still until the pipeline answers on time, cycle after cycle.
            self.consecutive = if on_time { self.consecutive + 1 } else { 0 };
            self.cycle += 1;
            if self.consecutive >= WARMUP_CYCLES {
                self.close_loop();
            }
            return;
        };
        let stopping = self.stop_requested_ns.is_some();
        // A brake from safety, or any command not from the pipeline: the
        // drive brakes itself (it never applies a payload it was not sent to).
        let brake_sent = for_now
            && (self.newest_flags & (flags::BRAKE | flags::STALE) != 0 || !self.newest_pipeline);
        let holding =
            !for_now && self.applied_for.is_some() && self.hold_age < self.deadline_cycles;
        let fresh = for_now || holding;
        if stopping || brake_sent || !fresh {
            if !fresh && !stopping && !self.timed_out {
                tracing::warn!(
                    cycle = self.cycle,
                    "no command for the arm's state within the hold: braking to rest"
                );
                self.report.command_timeouts += 1;
                self.timed_out = true;
            }
            self.report.stale_command_cycles += u64::from(!fresh && !stopping);
            for i in 0..n {
                self.applied[i] = kinematics::braked(sim.velocities()[i], self.amax_step[i]);
            }
            self.applied_for = None;
            self.hold_age = 0;
            self.braking = true;
        } else if for_now {
            self.applied.copy_from_slice(&self.newest_command);
            self.applied_for = Some(self.cycle);
            self.hold_age = 0;
            self.timed_out = false;
            self.braking = !self.newest_pipeline;
        } else {
            self.braking = false;
            // No command for this state yet: hold the applied one, one tick older.
            self.hold_age += 1;
            self.report.held_ticks += 1;
            if self.newest_cycle.is_some_and(|c| c + 1 >= self.cycle)
                && self.newest_state_cycle < self.cycle
            {
                // One came, but built for another state than the arm's.
                self.report.outdated_command_ticks += 1;
            }
        }
        self.monitor.check_hold(
            if self.braking && self.applied_for.is_none() {
                None
            } else {
                self.applied_for.map(|c| self.cycle - c)
            },
            self.deadline_cycles,
        );
        self.book_episode();
        self.monitor
            .check(sim.joints(), sim.velocities(), &self.applied);
        sim.command(&self.applied);
        sim.step(self.dt);
        self.arm
            .joint_positions_into(sim.joints(), &mut self.points);
        self.clearance.check(&self.points);
        let (c, own) = self.clearance.last();
        let clearance = if c.is_finite() { c } else { f64::NAN };
        let self_clearance = if own.is_finite() { own } else { f64::NAN };
        let r = &mut self.report;
        r.contact |= c <= 0.0;
        r.self_contact |= own <= 0.0;
        if self.since_disturbance < SETTLE_CYCLES {
            self.report.disturbed_cycles += 1;
        }
        self.speed_ratio = 0.0;
        self.accel_ratio = 0.0;
        for i in 0..n {
            let v = sim.velocities()[i];
            self.speed_ratio = self.speed_ratio.max(v.abs() / self.vmax[i]);
            self.accelerations[i] = (v - self.prev_velocity[i]) / self.dt;
            self.accel_ratio = self
                .accel_ratio
                .max(self.accelerations[i].abs() * self.dt / self.amax_step[i]);
            self.prev_velocity[i] = v;
        }
        let r = &mut self.report;
        r.max_joint_speed_ratio = r.max_joint_speed_ratio.max(self.speed_ratio);
        self.advanced = for_now && !stopping && !brake_sent && self.newest_pipeline;
        if self.advanced {
            self.task_cycle += 1;
        }
        if self.braking {
            self.report.braking_cycles += 1;
        }
        self.pending_row = Some(PendingRow {
            t: (self.cycle + 1 - start) as f64 * self.dt,
            clearance,
            self_clearance,
            end_to_end_ns: if fresh { self.newest_e2e_ns } else { 0 },
            command_age: self
                .newest_cycle
                .map_or(u64::MAX, |c| self.cycle.saturating_sub(c)),
        });
        self.cycle += 1;
    }

    pub(crate) fn close_loop(&mut self) {
        self.run_start = Some(self.cycle);
        self.run_start_ns = now_ns();
        self.book.start_at(self.cycle);
        self.report.warmup_cycles = self.cycle;
        if let Some(launch) = self.launch_ns {
            self.report.startup_ms = Some(self.run_start_ns.saturating_sub(launch) as f64 / 1e6);
        }
        tracing::info!(cycle = self.cycle, "loop closed: running");
    }

    /// A braking tick opens a disturbance episode; the first tick that applies
    /// a pipeline command again closes it.
    pub(crate) fn book_episode(&mut self) {
        match (self.episode, self.braking) {
            (None, true) => self.episode = Some((self.cycle, now_ns())),
            (Some((cycle, start_ns)), false) => {
                let gap = self.cycle - cycle;
                let r = &mut self.report;
                r.stalls += 1;
                r.longest_gap_cycles = r.longest_gap_cycles.max(gap);
                if r.episodes.len() < EPISODES_KEPT {
                    r.episodes.push(Episode {
                        start_ns,
                        end_ns: now_ns(),
                        gap_cycles: gap,
                    });
                }
                self.episode = None;
            }
            _ => {}
        }
    }

    /// Sends the last tick's trace: after `publish`, so it never delays the
    /// state the pipeline waits for. A failed send is counted, never fatal:
    /// nobody in the loop reads the trace.
    pub(crate) fn trace(&mut self, trace: &SliceOutlet<TraceHeader>, sim: &SimArm) {
        let Some(row) = self.pending_row.take() else {
            return;
        };
        let n = self.n;
        let tip = self.points.last().copied().unwrap_or_default();
        let header = TraceHeader {
            cycle: self.cycle,
            run_cycle: self.task_cycle,
            t_s: row.t,
            tip: [tip.x, tip.y],
            clearance_m: row.clearance,
            self_clearance_m: row.self_clearance,
            end_to_end_ns: row.end_to_end_ns,
            command_age: row.command_age,
            speed_ratio: self.speed_ratio,
            accel_ratio: self.accel_ratio,
            links: n as u32,
            flags: if self.braking {
                state_flags::BRAKING
            } else {
                0
            },
            cycles_since_disturbance: self.since_disturbance,
            _reserved: 0,
            state_ns: self.last_state_ns,
        };
        let sent = trace.send_quietly(4 * n, |p| {
            p[..n].copy_from_slice(sim.joints());
            p[n..2 * n].copy_from_slice(sim.velocities());
            p[2 * n..3 * n].copy_from_slice(&self.accelerations);
            p[3 * n..].copy_from_slice(&self.applied);
            header
        });
        match sent {
            Ok(()) => self.report.trace_rows += 1,
            Err(_) => self.report.trace_send_errors += 1,
        }
    }

    pub(crate) fn publish(
        &mut self,
        state: &SliceOutlet<StateHeader>,
        sim: &SimArm,
        timer: &PeriodicTimer,
    ) -> Result<(), bus::BusError> {
        let now = std::time::Instant::now();
        let next_tick_ns = timer
            .next_expiry(now)
            .map_or(0, |t| now_ns() + (t - now).as_nanos() as u64);
        let n = self.n;
        self.book.published(self.cycle);
        let (run_cycle, ph) = match self.run_start {
            Some(_) if self.done => (self.task_cycle, phase::DONE),
            Some(_) => (self.task_cycle, phase::RUNNING),
            None => (-1, phase::WARMUP),
        };
        let state_flags = if !self.advanced {
            state_flags::BRAKING
        } else {
            0
        } | if self.floor { state_flags::FLOOR } else { 0 };
        let quiet = self.defer_notify;
        self.notify_pending |= quiet;
        let state_ns = now_ns();
        self.last_state_ns = state_ns;
        let fill = |p: &mut [f64]| {
            p[..n].copy_from_slice(sim.joints());
            p[n..].copy_from_slice(sim.velocities());
            StateHeader {
                cycle: self.cycle,
                run_cycle,
                phase: ph,
                links: n as u32,
                cycles_since_disturbance: self.since_disturbance,
                flags: state_flags,
                config_hash: self.config_hash,
                task_hash: self.task_hash,
                next_tick_ns,
                stamps: Stamps {
                    state_ns,
                    ..Stamps::default()
                },
            }
        };
        if quiet {
            state.send_quietly(2 * n, fill)
        } else {
            state.send(2 * n, fill)
        }
    }
}
