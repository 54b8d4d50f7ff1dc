//! What arm_sim carries from one tick to the next, besides the arm's own
//! joints and velocities ([`crate::sim::SimArm`]): the run's fixed settings,
//! where the run is, the newest command, the drive's mode, what the last tick
//! measured, and the books and monitors the report is made from.

use std::path::Path;

use config::StackConfig;
use kinematics::{Arm, Drive};
use scene::Scene;

use crate::clearance_monitor::ClearanceMonitor;
use crate::cycle_book::CycleBook;
use crate::monitor::LimitMonitor;
use crate::report::{Report, EPISODES_KEPT};

/// At rest: every |q̇_i| at most this, rad/s. The controlled stop ends there,
/// and `polyarm chaos` judges "at rest" by it.
pub const REST_SPEED: f64 = 1e-9;

/// arm_sim's state between wake-ups: [`crate::tick`] steps it.
pub(crate) struct TickState {
    pub(crate) settings: TickSettings,
    pub(crate) run: RunProgress,
    pub(crate) newest: NewestCommand,
    pub(crate) drive: DriveMode,
    pub(crate) measures: TickMeasures,
    /// With a lead and a hybrid wait, a state is published without waking
    /// anyone: `safety` polls for it, and the planner, which works ahead, is
    /// woken once the state's command is back (or at the next tick), so that
    /// its wake-up never competes with the sense→act path for a core.
    /// This is set while a published state has not been notified yet.
    pub(crate) notify_pending: bool,
    /// How each cycle's command came back, and the latency of each hop.
    pub(crate) book: CycleBook,
    pub(crate) report: Report,
    pub(crate) monitor: LimitMonitor,
    /// Every link against every obstacle segment and every other link, each tick.
    pub(crate) clearance: ClearanceMonitor,
}

/// What the run was started with; fixed until it ends.
pub(crate) struct TickSettings {
    /// Links of the arm.
    pub(crate) n: usize,
    /// The cycle period, s.
    pub(crate) dt: f64,
    pub(crate) config_hash: u64,
    pub(crate) task_hash: u64,
    /// H: ticks an applied command may be held before the drive brakes.
    pub(crate) deadline_cycles: u64,
    pub(crate) vmax: Vec<f64>,
    /// a_i·dt: the largest velocity step a tick may command.
    pub(crate) amax_step: Vec<f64>,
    /// `lead_cycles`.
    pub(crate) lead: u32,
    /// States go out without a wake-up (see [`TickState::notify_pending`]).
    pub(crate) defer_notify: bool,
    /// Launch time (CLOCK_MONOTONIC ns), for the start-up measurement.
    pub(crate) launch_ns: Option<u64>,
    /// The longest a controlled stop may take, s (see [`rest_bound_s`]).
    pub(crate) rest_bound_s: f64,
    /// The [`bus::messages::state_flags`] every state carries: `FLOOR` for
    /// the bench's copy-forward floor (`--floor`), so that only floor
    /// stages run beside it; none otherwise.
    pub(crate) marks: u32,
    pub(crate) arm: Arm,
}

/// Where the run is: its cycle, task time, warm-up, disturbances and end.
pub(crate) struct RunProgress {
    /// The cycle of the next state to publish.
    pub(crate) cycle: u64,
    /// The cycle the loop closed at (None: still warming up), and when.
    pub(crate) run_start: Option<u64>,
    pub(crate) run_start_ns: u64,
    /// Task time in cycles: ticks since the loop closed that did not brake.
    pub(crate) task_cycle: i64,
    /// Warm-up: on-time commands from the whole pipeline in a row.
    pub(crate) consecutive: u32,
    /// Cycles since the last disturbed one (late, missing or filtered command).
    pub(crate) since_disturbance: u32,
    pub(crate) done: bool,
    /// The cycle whose command carried `done`: the run ends there.
    pub(crate) done_cycle: Option<u64>,
    /// A termination request came at this time: brake to rest, then exit.
    pub(crate) stop_requested_ns: Option<u64>,
    /// The running disturbance episode: its first braking cycle and time.
    pub(crate) episode: Option<(u64, u64)>,
}

/// The newest well-formed command that came back, and what it answers.
pub(crate) struct NewestCommand {
    /// q̇ per joint.
    pub(crate) velocities: Vec<f64>,
    /// Its pipeline cycle.
    pub(crate) cycle: Option<u64>,
    /// The state its limit rows were built against.
    pub(crate) state_cycle: u64,
    /// It came through the whole pipeline (not a stale brake).
    pub(crate) pipeline: bool,
    pub(crate) flags: u32,
    /// Its end-to-end latency, ns.
    pub(crate) end_to_end_ns: u64,
    /// The newest state cycle any valid command answered (a brake too).
    pub(crate) answered_cycle: Option<u64>,
}

/// The drive's mode: applying a command (and which state cycle it was built
/// for), holding it, or braking.
pub(crate) struct DriveMode {
    /// The command this tick applied (pipeline command or brake).
    pub(crate) applied: Vec<f64>,
    /// The state cycle the applied command was built for; None while braking.
    pub(crate) applied_for: Option<u64>,
    /// Ticks the applied command has been held past its own tick.
    pub(crate) hold_age: u64,
    /// The hold ran out without a command; warned once until one comes.
    pub(crate) timed_out: bool,
    /// This tick braked (own deadline, stale brake, controlled stop).
    pub(crate) braking: bool,
    /// This tick applied a pipeline command built for its own state: task
    /// time advanced (a hold or a brake keeps it still, so no task cycle is
    /// skipped and the planner's references stay in step).
    pub(crate) advanced: bool,
}

/// What the last tick measured, for its trace and the next state.
pub(crate) struct TickMeasures {
    /// Joint positions of the arm, base first.
    pub(crate) points: Vec<nalgebra::Vector2<f64>>,
    pub(crate) accelerations: Vec<f64>,
    pub(crate) prev_velocity: Vec<f64>,
    /// Largest |q̇_i| / q̇_max,i of the last tick.
    pub(crate) speed_ratio: f64,
    /// Largest |q̈_i| / q̈_max,i of the last tick.
    pub(crate) accel_ratio: f64,
    /// The scalars of the last tick's trace, sent after the state is out.
    pub(crate) pending_row: Option<PendingRow>,
    /// When the newest state was published, ns.
    pub(crate) last_state_ns: u64,
}

/// What a trace needs from the tick besides the arm's own state.
pub(crate) struct PendingRow {
    pub(crate) t: f64,
    pub(crate) clearance: f64,
    pub(crate) self_clearance: f64,
    pub(crate) end_to_end_ns: u64,
    pub(crate) command_age: u64,
}

/// The longest a controlled stop may take, s: the drive's brake from the
/// fastest allowed speed of the slowest joint (with lag, the velocity follows
/// the brake late), plus the hold.
pub(crate) fn rest_bound_s(vmax: &[f64], drive: &Drive, dt: f64, deadline_cycles: u64) -> f64 {
    (0..vmax.len())
        .map(|i| {
            let (mut v, mut ticks) = (vmax[i], 0u64);
            while v.abs() > REST_SPEED && ticks < 10_000_000 {
                let u = kinematics::braked(v, drive.brake_step[i]);
                v = kinematics::drive::lagged(v, u, drive.blend);
                ticks += 1;
            }
            ticks as f64 * dt
        })
        .fold(0.0, f64::max)
        + (deadline_cycles + 1) as f64 * dt
}

impl TickSettings {
    /// The settings of `config` for `arm`, started from the task of
    /// `task_hash`; `launch_ns` and `floor` as given on the command line.
    pub(crate) fn new(
        config: &StackConfig,
        arm: Arm,
        task_hash: u64,
        launch_ns: Option<u64>,
        floor: bool,
    ) -> Self {
        let n = arm.links();
        let dt = config.period_s();
        let vmax = config.velocity_limits();
        let amax = config.acceleration_limits();
        let deadline_cycles = u64::from(config.deadline_cycles());
        let drive = Drive::new(
            &amax,
            dt,
            config.arm.actuator_lag_s,
            config.deadline_cycles(),
        );
        TickSettings {
            n,
            dt,
            config_hash: config.stack_hash(),
            task_hash,
            deadline_cycles,
            rest_bound_s: rest_bound_s(&vmax, &drive, dt, deadline_cycles),
            amax_step: amax.iter().map(|a| a * dt).collect(),
            vmax,
            lead: config.lead_cycles(),
            defer_notify: config.lead_cycles() > 0
                && config.node.wait == config::WaitStrategy::Hybrid,
            launch_ns,
            marks: if floor {
                bus::messages::state_flags::FLOOR
            } else {
                0
            },
            arm,
        }
    }
}

impl RunProgress {
    /// Warming up at cycle 0.
    fn new() -> Self {
        RunProgress {
            cycle: 0,
            run_start: None,
            run_start_ns: 0,
            task_cycle: 0,
            consecutive: 0,
            since_disturbance: u32::MAX,
            done: false,
            done_cycle: None,
            stop_requested_ns: None,
            episode: None,
        }
    }
}

impl NewestCommand {
    /// None yet, for `n` joints.
    fn new(n: usize) -> Self {
        NewestCommand {
            velocities: vec![0.0; n],
            cycle: None,
            state_cycle: 0,
            pipeline: false,
            flags: 0,
            end_to_end_ns: 0,
            answered_cycle: None,
        }
    }
}

impl DriveMode {
    /// Nothing applied yet, for `n` joints.
    fn new(n: usize) -> Self {
        DriveMode {
            applied: vec![0.0; n],
            applied_for: None,
            hold_age: 0,
            timed_out: false,
            braking: false,
            advanced: false,
        }
    }
}

impl TickMeasures {
    /// Nothing measured yet, for `n` joints (allocated once).
    fn new(n: usize) -> Self {
        TickMeasures {
            points: Vec::with_capacity(n + 1),
            accelerations: vec![0.0; n],
            prev_velocity: vec![0.0; n],
            speed_ratio: 0.0,
            accel_ratio: 0.0,
            pending_row: None,
            last_state_ns: 0,
        }
    }
}

impl TickState {
    /// Warming up at cycle 0, in `scene` (its obstacles), with the joint
    /// limits `qmin`, `qmax` and the rest of the limits from `config`.
    pub(crate) fn new(
        settings: TickSettings,
        config: &StackConfig,
        scene: &Scene,
        (qmin, qmax): (&[f64], &[f64]),
    ) -> Self {
        let n = settings.n;
        let amax = config.acceleration_limits();
        let mut book = CycleBook::default();
        book.period_ns = (settings.dt * 1e9).round() as u64;
        TickState {
            run: RunProgress::new(),
            newest: NewestCommand::new(n),
            drive: DriveMode::new(n),
            measures: TickMeasures::new(n),
            notify_pending: false,
            book,
            report: Report {
                rate_hz: config.rate_hz,
                links: n,
                rest_bound_s: settings.rest_bound_s,
                // Allocated once: a tick never grows it.
                episodes: Vec::with_capacity(EPISODES_KEPT),
                ..Default::default()
            },
            clearance: ClearanceMonitor::new(
                &scene.obstacles,
                config.safety.clearance_m,
                config.safety.self_clearance_m,
                n,
            ),
            monitor: LimitMonitor::new(&settings.vmax, &amax, qmin, qmax, settings.dt),
            settings,
        }
    }

    /// The report at the end of the run: the monitors', and the cycle book
    /// closed (`.hgrm` files into `hgrm_dir`, if given).
    pub(crate) fn into_report(self, hgrm_dir: Option<&Path>) -> Report {
        let TickState {
            mut book,
            run,
            mut report,
            monitor,
            clearance,
            ..
        } = self;
        report.limit_violations = monitor.seen;
        report.clearance_violations = clearance.report();
        report.min_clearance_m = report.clearance_violations.obstacles.min_m;
        report.min_self_clearance_m = report.clearance_violations.self_links.min_m;
        report.max_joint_accel_ratio = monitor.seen.acceleration.worst_ratio;
        if run.run_start.is_some() {
            let end_cycle = run.done_cycle.map_or(run.cycle, |c| c + 1);
            report.close_cycles(&mut book, end_cycle, run.run_start_ns, hgrm_dir);
        }
        report
    }
}
