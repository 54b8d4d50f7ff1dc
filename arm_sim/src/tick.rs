//! arm_sim's step over the bus ports it is handed: take the commands that
//! came back, choose what the arm does this tick (pipeline command, hold, or
//! brake), check it, integrate, and publish the next state and the trace.

use bus::messages::{
    flags, phase, state_flags, CommandHeader, Stamps, StateHeader, TraceHeader, SETTLE_CYCLES,
};
use bus::node::InputGuard;
use bus::ports::{SliceInlet, SliceOutlet};
use bus::runtime::Wake;
use bus::time::now_ns;
use bus::timer::PeriodicTimer;

use crate::cycle_book::Returned;
use crate::report::{Episode, EPISODES_KEPT};
use crate::sim::{ArmDriver, SimArm};
use crate::tick_state::PendingRow;
pub(crate) use crate::tick_state::TickState;
pub use crate::tick_state::REST_SPEED;

/// Consecutive on-time commands from the whole pipeline that close the loop.
const WARMUP_CYCLES: u32 = 10;

impl TickState {
    /// Books and keeps every pending command (arrival = now). Malformed ones
    /// are dropped and counted; they never become the newest.
    pub(crate) fn take_commands(
        &mut self,
        commands: &SliceInlet<CommandHeader>,
        guard: &InputGuard,
        wake: Wake,
    ) -> anyhow::Result<()> {
        let arrival = now_ns();
        let mut mismatch = None;
        wake.drain(commands, |h: &CommandHeader, payload: &[f64]| {
            let well_formed = match guard.command(h, payload) {
                Ok(well_formed) => well_formed,
                Err(e) => {
                    mismatch = Some(e);
                    return;
                }
            };
            let well_formed =
                well_formed && h.state_cycle <= self.run.cycle && h.cycle <= self.run.cycle;
            if !well_formed {
                self.report.bad_commands += 1;
                return;
            }
            let pipeline = h.flags & flags::STALE == 0;
            self.newest.answered_cycle = Some(
                self.newest
                    .answered_cycle
                    .map_or(h.cycle, |a| a.max(h.cycle)),
            );
            if self.newest.cycle.is_none() || h.state_cycle >= self.newest.state_cycle {
                self.newest.velocities.copy_from_slice(payload);
                self.newest.cycle = Some(h.cycle);
                self.newest.state_cycle = h.state_cycle;
                self.newest.pipeline = pipeline;
                self.newest.flags = h.flags;
                self.newest.end_to_end_ns = if pipeline {
                    arrival.saturating_sub(h.stamps.state_ns)
                } else {
                    0
                };
            }
            if self.run.run_start.is_some() && pipeline {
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
                    self.run.cycle,
                );
                if h.flags & flags::DONE != 0 && !self.run.done {
                    self.run.done = true;
                    self.run.done_cycle = Some(h.cycle);
                }
            }
        });
        mismatch.map_or(Ok(()), |e| Err(e.into()))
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
        let for_now = self.newest.cycle.is_some() && self.newest.state_cycle == self.run.cycle;
        let on_time = self.book_disturbance();
        let Some(start) = self.run.run_start else {
            // Warm-up: hold still until the pipeline answers on time, cycle after cycle.
            self.run.consecutive = if on_time { self.run.consecutive + 1 } else { 0 };
            self.run.cycle += 1;
            if self.run.consecutive >= WARMUP_CYCLES {
                self.close_loop();
            }
            return;
        };
        let stopping = self.run.stop_requested_ns.is_some();
        // A brake from safety, or any command not from the pipeline: the
        // drive brakes itself (it never applies a payload it was not sent to).
        let brake_sent = for_now
            && (self.newest.flags & (flags::BRAKE | flags::STALE) != 0 || !self.newest.pipeline);
        let holding = !for_now
            && self.drive.applied_for.is_some()
            && self.drive.hold_age < self.settings.deadline_cycles;
        let fresh = for_now || holding;
        if stopping || brake_sent || !fresh {
            self.brake(sim, fresh, stopping);
        } else if for_now {
            self.apply_newest();
        } else {
            self.hold();
        }
        self.monitor.check_hold(
            if self.drive.braking && self.drive.applied_for.is_none() {
                None
            } else {
                self.drive.applied_for.map(|c| self.run.cycle - c)
            },
            self.settings.deadline_cycles,
        );
        self.book_episode();
        self.monitor
            .check(sim.joints(), sim.velocities(), &self.drive.applied);
        sim.command(&self.drive.applied);
        sim.step(self.settings.dt);
        let (clearance, self_clearance) = self.check_clearance(sim);
        if self.run.since_disturbance < SETTLE_CYCLES {
            self.report.disturbed_cycles += 1;
        }
        self.measure_rates(sim);
        let r = &mut self.report;
        r.max_joint_speed_ratio = r.max_joint_speed_ratio.max(self.measures.speed_ratio);
        self.drive.advanced = for_now && !stopping && !brake_sent && self.newest.pipeline;
        if self.drive.advanced {
            self.run.task_cycle += 1;
        }
        if self.drive.braking {
            self.report.braking_cycles += 1;
        }
        self.measures.pending_row = Some(PendingRow {
            t: (self.run.cycle + 1 - start) as f64 * self.settings.dt,
            clearance,
            self_clearance,
            end_to_end_ns: if fresh { self.newest.end_to_end_ns } else { 0 },
            command_age: self
                .newest
                .cycle
                .map_or(u64::MAX, |c| self.run.cycle.saturating_sub(c)),
        });
        self.run.cycle += 1;
    }

    /// Counts the cycles since the last disturbed one: the command was not
    /// there on time, or a limit, a fallback or a stale brake changed it. Only
    /// undisturbed cycles measure the method itself. Whether the newest
    /// command came on time from the whole pipeline.
    fn book_disturbance(&mut self) -> bool {
        let on_time = self.newest.pipeline && self.newest.cycle == Some(self.run.cycle);
        let unfiltered = self.newest.flags
            & (flags::QP_ACTIVE | flags::FALLBACK | flags::STALE | flags::BRAKE)
            == 0;
        let on_time_unfiltered = on_time && unfiltered;
        self.run.since_disturbance = if on_time_unfiltered {
            self.run.since_disturbance.saturating_add(1)
        } else {
            0
        };
        on_time
    }

    /// The drive brakes: a brake was sent, a stop was requested, or no
    /// command is `fresh` (warned once, when the hold runs out).
    fn brake(&mut self, sim: &SimArm, fresh: bool, stopping: bool) {
        if !fresh && !stopping && !self.drive.timed_out {
            tracing::warn!(
                cycle = self.run.cycle,
                "no command for the arm's state within the hold: braking to rest"
            );
            self.report.command_timeouts += 1;
            self.drive.timed_out = true;
        }
        self.report.stale_command_cycles += u64::from(!fresh && !stopping);
        for i in 0..self.settings.n {
            self.drive.applied[i] =
                kinematics::braked(sim.velocities()[i], self.settings.amax_step[i]);
        }
        self.drive.applied_for = None;
        self.drive.hold_age = 0;
        self.drive.braking = true;
    }

    /// The newest command was built for this state: apply it.
    fn apply_newest(&mut self) {
        self.drive.applied.copy_from_slice(&self.newest.velocities);
        self.drive.applied_for = Some(self.run.cycle);
        self.drive.hold_age = 0;
        self.drive.timed_out = false;
        self.drive.braking = !self.newest.pipeline;
    }

    /// No command for this state yet: hold the applied one, one tick older.
    fn hold(&mut self) {
        self.drive.braking = false;
        self.drive.hold_age += 1;
        self.report.held_ticks += 1;
        if self.newest.cycle.is_some_and(|c| c + 1 >= self.run.cycle)
            && self.newest.state_cycle < self.run.cycle
        {
            // One came, but built for another state than the arm's.
            self.report.outdated_command_ticks += 1;
        }
    }

    /// Checks the arm's new pose against the obstacles and itself, and books
    /// any contact; the clearances for the trace (NaN when not finite).
    fn check_clearance(&mut self, sim: &SimArm) -> (f64, f64) {
        self.settings
            .arm
            .joint_positions_into(sim.joints(), &mut self.measures.points);
        self.clearance.check(&self.measures.points);
        let (c, own) = self.clearance.last();
        let clearance = if c.is_finite() { c } else { f64::NAN };
        let self_clearance = if own.is_finite() { own } else { f64::NAN };
        let r = &mut self.report;
        r.contact |= c <= 0.0;
        r.self_contact |= own <= 0.0;
        (clearance, self_clearance)
    }

    /// This tick's accelerations and its largest speed and acceleration
    /// ratios to the limits.
    fn measure_rates(&mut self, sim: &SimArm) {
        let (dt, m) = (self.settings.dt, &mut self.measures);
        m.speed_ratio = 0.0;
        m.accel_ratio = 0.0;
        for i in 0..self.settings.n {
            let v = sim.velocities()[i];
            m.speed_ratio = m.speed_ratio.max(v.abs() / self.settings.vmax[i]);
            m.accelerations[i] = (v - m.prev_velocity[i]) / dt;
            m.accel_ratio = m
                .accel_ratio
                .max(m.accelerations[i].abs() * dt / self.settings.amax_step[i]);
            m.prev_velocity[i] = v;
        }
    }

    pub(crate) fn close_loop(&mut self) {
        self.run.run_start = Some(self.run.cycle);
        self.run.run_start_ns = now_ns();
        self.book.start_at(self.run.cycle);
        self.report.warmup_cycles = self.run.cycle;
        if let Some(launch) = self.settings.launch_ns {
            self.report.startup_ms =
                Some(self.run.run_start_ns.saturating_sub(launch) as f64 / 1e6);
        }
        tracing::info!(cycle = self.run.cycle, "loop closed: running");
    }

    /// A braking tick opens a disturbance episode; the first tick that applies
    /// a pipeline command again closes it.
    pub(crate) fn book_episode(&mut self) {
        match (self.run.episode, self.drive.braking) {
            (None, true) => self.run.episode = Some((self.run.cycle, now_ns())),
            (Some((cycle, start_ns)), false) => {
                let gap = self.run.cycle - cycle;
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
                self.run.episode = None;
            }
            _ => {}
        }
    }

    /// Sends the last tick's trace: after `publish`, so it never delays the
    /// state the pipeline waits for. A failed send is counted, never fatal:
    /// nobody in the loop reads the trace.
    pub(crate) fn trace(&mut self, trace: &SliceOutlet<TraceHeader>, sim: &SimArm) {
        let Some(row) = self.measures.pending_row.take() else {
            return;
        };
        let n = self.settings.n;
        let tip = self.measures.points.last().copied().unwrap_or_default();
        let header = TraceHeader {
            cycle: self.run.cycle,
            run_cycle: self.run.task_cycle,
            t_s: row.t,
            tip: [tip.x, tip.y],
            clearance_m: row.clearance,
            self_clearance_m: row.self_clearance,
            end_to_end_ns: row.end_to_end_ns,
            command_age: row.command_age,
            speed_ratio: self.measures.speed_ratio,
            accel_ratio: self.measures.accel_ratio,
            links: n as u32,
            flags: if self.drive.braking {
                state_flags::BRAKING
            } else {
                0
            },
            cycles_since_disturbance: self.run.since_disturbance,
            _reserved: 0,
            state_ns: self.measures.last_state_ns,
        };
        let sent = trace.send_quietly(4 * n, |p| {
            p[..n].copy_from_slice(sim.joints());
            p[n..2 * n].copy_from_slice(sim.velocities());
            p[2 * n..3 * n].copy_from_slice(&self.measures.accelerations);
            p[3 * n..].copy_from_slice(&self.drive.applied);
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
        let n = self.settings.n;
        self.book.published(self.run.cycle);
        let (run_cycle, ph) = match self.run.run_start {
            Some(_) if self.run.done => (self.run.task_cycle, phase::DONE),
            Some(_) => (self.run.task_cycle, phase::RUNNING),
            None => (-1, phase::WARMUP),
        };
        let state_flags = if !self.drive.advanced {
            state_flags::BRAKING
        } else {
            0
        } | self.settings.marks;
        let quiet = self.settings.defer_notify;
        self.notify_pending |= quiet;
        let state_ns = now_ns();
        self.measures.last_state_ns = state_ns;
        let fill = |p: &mut [f64]| {
            p[..n].copy_from_slice(sim.joints());
            p[n..].copy_from_slice(sim.velocities());
            StateHeader {
                cycle: self.run.cycle,
                run_cycle,
                phase: ph,
                links: n as u32,
                cycles_since_disturbance: self.run.since_disturbance,
                flags: state_flags,
                config_hash: self.settings.config_hash,
                task_hash: self.settings.task_hash,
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
