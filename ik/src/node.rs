//! The IK process: wakes on each setpoint and publishes the joint reference.

use bus::messages::{flags, state_flags, ReferenceHeader, SetpointMsg, StateHeader};
use bus::node::{finish, init_logging, CommonArgs};
use bus::runtime::{Flow, Newest, RuntimeBuilder, Stage, Wake};
use bus::time::now_ns;
use bus::topics::{SetpointInlet, SliceInlet, SliceOutlet};
use bus::{topics, IkSolver};
use kinematics::{Arm, Order, ShapeParams, Structure};
use nalgebra::Vector2;
use serde::Serialize;

use crate::solver::{PinvIk, PolygonIk, Setpoint};

/// `ik [--solver polygon|pinv]` + the common arguments.
#[derive(Debug, clap::Parser)]
#[command(name = "ik", about = "polyarm IK: tip setpoints → joint references")]
pub struct Args {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Overrides `ik.solver` of the config.
    #[arg(long, value_enum)]
    pub solver: Option<crate::SolverKind>,
    /// The bench's copy-forward floor (set by `polyarm bench` alone): refuses
    /// to run beside an arm_sim that is not the floor's.
    #[arg(long, hide = true)]
    pub floor: bool,
}

#[derive(Debug, Default, Serialize)]
struct Report {
    solver: &'static str,
    cycles: u64,
    failed_cycles: u64,
    resets: u64,
    max_compute_ns: u64,
    /// Time from a setpoint's arrival to its reference's send, ns.
    compute_ns: bus::stats::Percentiles,
    /// States or setpoints dropped as malformed (wrong length, non-finite,
    /// going backwards), and setpoints superseded by a newer one in the same
    /// wake (solved in order, but not sent).
    bad_inputs: u64,
    superseded_setpoints: u64,
    runtime: bus::runtime::RuntimeReport,
    realtime: bus::node::Realtime,
}

enum Active {
    Polygon(PolygonIk),
    Pinv(PinvIk),
}

/// Runs the IK until the task is done or a signal arrives.
///
/// # Errors
/// Bad configuration, a bus failure (e.g. another IK already publishes), or a config mismatch.
pub fn run(args: Args) -> anyhow::Result<()> {
    init_logging("ik");
    let mut config = args.common.load_config(&[])?;
    if let Some(s) = args.solver {
        config.ik.solver = match s {
            crate::SolverKind::Polygon => IkSolver::Polygon,
            crate::SolverKind::Pinv => IkSolver::Pinv,
        };
    }
    let arm = Arm::new(config.links, config.link_length)?;
    let n = arm.links();
    let dt = config.period_s();
    let config_hash = config.stack_hash();
    let ns = config.namespace.clone();
    let gap_cycles = u64::from(config.deadline_cycles);

    let node = topics::create_node("ik", &ns)?;
    let setpoints = topics::setpoint_inlet(&node, &ns)?;
    let state = topics::state_inlet(&node, &ns)?;
    let reference = topics::reference_outlet(&node, &ns, n)?;
    let mut runtime = RuntimeBuilder::new("ik", &config).create()?;
    tracing::info!(solver = config.ik.solver.name(), namespace = %ns, "ik up");

    let active = match config.ik.solver {
        IkSolver::Polygon => Active::Polygon(PolygonIk::new(&arm)),
        IkSolver::Pinv => Active::Pinv(PinvIk::new(&arm)),
    };
    let mut stage = IkStage {
        setpoints: &setpoints,
        state: &state,
        reference: &reference,
        active,
        solver: config.ik.solver,
        default_structure: Structure::arc(n, false)?,
        config_hash,
        dt,
        gap_cycles,
        floor: args.floor,
        measured: vec![0.0; n],
        have_state: false,
        last_cycle: None,
        q: vec![0.0; n],
        qd: vec![0.0; n],
        qdd: vec![0.0; n],
        failing: false,
        pending: Vec::with_capacity(topics::BUFFER),
        hist: bus::stats::latency_histogram(),
        report: Report {
            solver: config.ik.solver.name(),
            realtime: bus::node::apply_realtime(&config, 0, 80),
            ..Default::default()
        },
    };
    let result = runtime.run(&mut stage, &[&setpoints.listener, &state.listener], None);
    let mut report = stage.report;
    report.compute_ns = bus::stats::Percentiles::of(&stage.hist);
    report.runtime = runtime.report().clone();
    finish(args.common.report.as_deref(), &report, result.err())
}

/// The IK's per-wake step: the newest measured joints, then the newest valid
/// setpoint solved into one reference.
struct IkStage<'a> {
    setpoints: &'a SetpointInlet,
    state: &'a SliceInlet<StateHeader>,
    reference: &'a SliceOutlet<ReferenceHeader>,
    active: Active,
    solver: IkSolver,
    default_structure: Structure,
    config_hash: u64,
    dt: f64,
    /// A setpoint more than this many cycles after the last one restarts the
    /// IK from the measured joints.
    gap_cycles: u64,
    floor: bool,
    measured: Vec<f64>,
    have_state: bool,
    last_cycle: Option<u64>,
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    failing: bool,
    /// The valid setpoints of one wake, oldest first (capacity: the buffer).
    pending: Vec<SetpointMsg>,
    hist: bus::stats::Histogram<u64>,
    report: Report,
}

impl Stage for IkStage<'_> {
    /// Run without a timer, a wake is always an input.
    fn process(&mut self, _: Wake) -> anyhow::Result<Flow> {
        let n = self.measured.len();
        let (measured, have_state, bad) = (
            &mut self.measured,
            &mut self.have_state,
            &mut self.report.bad_inputs,
        );
        let mut floor_ok = true;
        self.state.drain(|h, payload| {
            if payload.len() == 2 * n && payload[..n].iter().all(|v| v.is_finite()) {
                measured.copy_from_slice(&payload[..n]);
                *have_state = true;
                floor_ok = h.flags & state_flags::FLOOR != 0;
            } else {
                *bad += 1;
            }
        });
        if self.floor && *have_state && !floor_ok {
            anyhow::bail!("the floor ik refuses to run beside a non-floor arm_sim");
        }
        let mut newest = Newest::default();
        let mut mismatch = None;
        let pending = &mut self.pending;
        pending.clear();
        self.setpoints.drain(|m| {
            if m.config_hash != self.config_hash {
                mismatch = Some(m.config_hash);
                return;
            }
            let finite = m
                .position
                .iter()
                .chain(&m.velocity)
                .chain(&m.acceleration)
                .chain(&m.line)
                .chain(&m.bend)
                .all(|v| v.is_finite());
            if !finite || self.last_cycle.is_some_and(|c| m.cycle < c) {
                *bad += 1;
                return;
            }
            newest.take(m.since_cycle);
            // At most the subscriber's buffer arrives per wake; the capacity is that.
            if pending.len() < pending.capacity() {
                pending.push(*m);
            }
        });
        if let Some(theirs) = mismatch {
            anyhow::bail!(
                "config mismatch: planner runs stack hash {theirs:016x}, ik {:016x}",
                self.config_hash
            );
        }
        self.report.superseded_setpoints += newest.superseded;
        let Some(last) = self.pending.last().copied() else {
            return Ok(Flow::Continue);
        };
        if !self.have_state {
            return Ok(Flow::Continue);
        }
        // Every pending setpoint is solved in order, so that an IK that follows
        // a path (the pseudo-inverse integrates along it) never jumps; only
        // the newest is sent, answering for the rest.
        let since = newest.since(last.cycle, self.last_cycle);
        for i in 0..self.pending.len() - 1 {
            let m = self.pending[i];
            self.solve(&m, None)?;
        }
        self.solve(&last, Some(since))
    }
}

impl IkStage<'_> {
    /// Solves `m`; sends the reference when `send` gives its `since_cycle`.
    fn solve(&mut self, m: &SetpointMsg, send: Option<u64>) -> anyhow::Result<Flow> {
        let n = self.measured.len();
        let started = now_ns();
        // The time since the last solved setpoint: one period, or more when
        // newer setpoints superseded older ones (q̈_ref is a difference over it).
        let periods = self
            .last_cycle
            .map_or(1, |c| m.cycle.saturating_sub(c).max(1));
        let elapsed = self.dt * periods as f64;
        // Start (or restart after a gap) from the arm's measured joints.
        if self
            .last_cycle
            .is_none_or(|c| m.cycle > c + self.gap_cycles)
        {
            self.report.resets += 1;
            match &mut self.active {
                Active::Polygon(ik) => ik.reset_to(&self.measured),
                Active::Pinv(ik) => ik.reset_to(&self.measured),
            }
        }
        self.last_cycle = Some(m.cycle);
        let structure = if m.flags & flags::HAS_SHAPE != 0 {
            let order = if m.order == 1 {
                Order::LineFirst
            } else {
                Order::ArcFirst
            };
            Structure::new(
                m.arc_links as usize,
                m.line_links as usize,
                order,
                m.mirrored != 0,
            )
            .unwrap_or(self.default_structure)
        } else {
            self.default_structure
        };
        let sp = Setpoint {
            position: Vector2::new(m.position[0], m.position[1]),
            velocity: Vector2::new(m.velocity[0], m.velocity[1]),
            acceleration: Vector2::new(m.acceleration[0], m.acceleration[1]),
            structure,
            line: ShapeParams::new(0.0, 0.0, m.line[0]).with_bend(m.bend[0]),
            line_rates: ShapeParams::new(0.0, 0.0, m.line[1]).with_bend(m.bend[1]),
            line_accelerations: ShapeParams::new(0.0, 0.0, m.line[2]).with_bend(m.bend[2]),
        };
        let (q, qd, qdd) = (&mut self.q, &mut self.qd, &mut self.qdd);
        let solved = match &mut self.active {
            // The floor copies its input forward: the setpoint into q, no solve.
            _ if self.floor => {
                q.fill(0.0);
                q[0] = sp.position.x;
                q[1] = sp.position.y;
                Ok(())
            }
            Active::Polygon(ik) => ik.solve_into(&sp, q, qd, qdd),
            Active::Pinv(ik) => ik.solve_into(&sp, elapsed, q, qd, qdd),
        };
        if let Err(e) = solved {
            self.report.failed_cycles += 1;
            if !self.failing {
                tracing::warn!(
                    cycle = m.cycle,
                    "ik cannot solve this setpoint, sending nothing: {e}"
                );
                self.failing = true;
            }
            return Ok(Flow::Continue);
        }
        self.failing = false;
        let Some(since) = send else {
            return Ok(Flow::Continue);
        };
        let compute_ns = now_ns().saturating_sub(started);
        self.report.max_compute_ns = self.report.max_compute_ns.max(compute_ns);
        let _ = self.hist.record(compute_ns.max(1));
        let (config_hash, solver) = (self.config_hash, self.solver.code());
        self.reference.send(3 * n, |payload| {
            payload[..n].copy_from_slice(&self.q);
            payload[n..2 * n].copy_from_slice(&self.qd);
            payload[2 * n..].copy_from_slice(&self.qdd);
            let mut stamps = m.stamps;
            stamps.ik_ns = now_ns();
            ReferenceHeader {
                cycle: m.cycle,
                since_cycle: since,
                run_cycle: m.run_cycle,
                config_hash,
                stamps,
                links: n as u32,
                flags: m.flags & flags::DONE,
                solver,
                _reserved: 0,
                compute_ns,
            }
        })?;
        self.report.cycles += 1;
        Ok(if m.flags & flags::DONE != 0 {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }
}
