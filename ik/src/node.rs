//! The IK process: wakes on each setpoint and publishes the joint reference.
//!
//! Setpoints are keyed by task cycle. Each new one is solved in order and its
//! reference sent, so a path-following IK (the pseudo-inverse) never jumps and
//! `safety` gets every reference it will need. One the IK has already solved
//! (the planner repeats its window while task time stands still) is sent again
//! as it was, from a ring: a repeat changes nothing.

use bus::iceoryx2::prelude::{ipc, Node};
use bus::messages::{flags, ReferenceHeader, SetpointMsg, StateHeader};
use bus::node::{CommonArgs, InputGuard, Mismatch, NodeProgram, Process, Wiring};
use bus::ports::{SetpointInlet, SliceInlet, SliceOutlet};
use bus::ring::KeyedRing;
use bus::runtime::{Flow, Stage, Wake};
use bus::time::now_ns;
use bus::Namespace;
use config::{IkSolver, Role, StackConfig};
use kinematics::{Arm, Order, ShapeParams, Structure};
use nalgebra::Vector2;
use serde::Serialize;

use crate::calculator::Setpoint;
use crate::floor::CopyForward;
use crate::nn::{Network, NnIk};
use crate::plugin::IkPlugin;
use crate::solver::{PinvIk, PolygonIk};

/// `ik [--solver polygon|pinv|nn]` + the common arguments.
#[derive(Debug, clap::Parser)]
#[command(name = "ik", about = "polyarm IK: tip setpoints → joint references")]
pub struct Args {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Overrides `ik.solver` of the config.
    #[arg(long, value_enum)]
    pub solver: Option<IkSolver>,
    /// The bench's copy-forward floor (set by `polyarm bench` alone): the
    /// [`CopyForward`] plugin, beside the floor's arm_sim only.
    #[arg(long, hide = true)]
    pub floor: bool,
}

#[derive(Debug, Default, Serialize)]
pub struct Report {
    solver: &'static str,
    cycles: u64,
    failed_cycles: u64,
    resets: u64,
    max_compute_ns: u64,
    /// Time from a setpoint's arrival to its reference's send, ns.
    compute_ns: bus::stats::Percentiles,
    /// States or setpoints dropped as malformed (wrong length, non-finite).
    bad_inputs: u64,
    /// Setpoints of a task cycle already solved: their reference went out again.
    resent_references: u64,
    /// Setpoints of a task cycle never solved, older than the newest solved
    /// (a buffer overflowed while the IK was stopped): the IK restarted there.
    old_setpoints: u64,
}

/// Runs the built-in IK the config (or `--solver`) names, or with `--floor`
/// the bench's copy-forward floor, until the task is done or a signal arrives.
///
/// # Errors
/// Bad configuration, a bus failure (e.g. another IK already publishes), or a config mismatch.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.floor {
        return run_stage(&args.common, true, CopyForward::new);
    }
    let solver = args.solver;
    let config = args.common.load_config(&[])?;
    match solver.unwrap_or(config.ik.solver) {
        IkSolver::Polygon => run_plugin(args.common, PolygonIk::new),
        IkSolver::Pinv => run_plugin(args.common, PinvIk::new),
        IkSolver::Nn => {
            // Read and checked before the node is up: a bad file is a one-line error.
            let arm = Arm::new(config.links, config.link_length)?;
            let net = Network::for_arm(arm.links(), config.ik.nn_weights.as_deref())?;
            let ik = NnIk::new(&arm, net)?;
            tracing::info!(sha256 = ik.network().sha256(), "nn weights checked");
            run_plugin(args.common, move |_| ik)
        }
    }
}

/// Runs `make(&arm)` as the stack's IK process until the task is done or a
/// signal arrives: a complete IK from an [`IkPlugin`].
///
/// # Errors
/// Bad configuration, a bus failure (e.g. another IK already publishes), or a config mismatch.
pub fn run_plugin<P: IkPlugin>(
    common: CommonArgs,
    make: impl FnOnce(&Arm) -> P,
) -> anyhow::Result<()> {
    run_stage(&common, false, make)
}

/// The IK process of `make(&arm)`; `floor`: beside the floor's arm_sim only.
fn run_stage<P: IkPlugin>(
    common: &CommonArgs,
    floor: bool,
    make: impl FnOnce(&Arm) -> P,
) -> anyhow::Result<()> {
    bus::node::run_node(common, &[], |config| {
        let arm = Arm::new(config.links, config.link_length)?;
        Ok(IkProgram {
            plugin: make(&arm),
            default_structure: Structure::arc(arm.links(), false)?,
            guard: InputGuard::new(Role::Ik, config).floor(floor),
            links: arm.links(),
        })
    })
}

/// The IK as the lifecycle runs it: a plugin, and what it checks.
struct IkProgram<P: IkPlugin> {
    plugin: P,
    default_structure: Structure,
    guard: InputGuard,
    links: usize,
}

/// The IK's ports: setpoints and states in, references out.
struct IkPorts {
    setpoints: SetpointInlet,
    state: SliceInlet<StateHeader>,
    reference: SliceOutlet<ReferenceHeader>,
}

impl<P: IkPlugin> NodeProgram for IkProgram<P> {
    const PROCESS: Process = Process::Stage(Role::Ik);
    type Ports = IkPorts;
    type Stage<'p>
        = IkStage<'p, P>
    where
        P: 'p;
    type Report = Report;

    fn open(&self, node: &Node<ipc::Service>, ns: &Namespace) -> anyhow::Result<IkPorts> {
        Ok(IkPorts {
            setpoints: bus::open::setpoint_inlet(node, ns)?,
            state: bus::open::state_inlet(node, ns)?,
            reference: bus::open::reference_outlet(node, ns, self.links)?,
        })
    }

    /// Only setpoints wake the IK: it reads the measured joints (for a reset)
    /// when one comes, so the states, one per cycle, cost it no wake-up.
    fn wiring(ports: &IkPorts) -> Wiring<'_> {
        Wiring {
            inputs: vec![&ports.setpoints],
            timer: None,
        }
    }

    fn stage<'p>(self, ports: &'p IkPorts, config: &StackConfig) -> anyhow::Result<IkStage<'p, P>>
    where
        P: 'p,
    {
        let n = self.links;
        tracing::info!(solver = P::NAME, "ik solver");
        Ok(IkStage {
            setpoints: &ports.setpoints,
            state: &ports.state,
            reference: &ports.reference,
            plugin: self.plugin,
            default_structure: self.default_structure,
            guard: self.guard,
            dt: config.period_s(),
            gap_cycles: u64::from(config.deadline_cycles()),
            measured_joints: vec![0.0; n],
            have_state: false,
            last_run_cycle: None,
            sent: KeyedRing::new(3 * n, bus::topics::BUFFER),
            failing: false,
            pending: Vec::with_capacity(bus::topics::BUFFER),
            hist: bus::stats::latency_histogram(),
            report: Report {
                solver: P::NAME,
                ..Default::default()
            },
        })
    }

    fn report(stage: IkStage<'_, P>) -> Report {
        let mut report = stage.report;
        report.compute_ns = bus::stats::Percentiles::of(&stage.hist);
        report
    }
}

/// The IK's per-wake step: the newest measured joints, then the newest valid
/// setpoint solved into one reference.
struct IkStage<'a, P: IkPlugin> {
    setpoints: &'a SetpointInlet,
    state: &'a SliceInlet<StateHeader>,
    reference: &'a SliceOutlet<ReferenceHeader>,
    plugin: P,
    default_structure: Structure,
    guard: InputGuard,
    dt: f64,
    /// A setpoint more than this many cycles after the last one restarts the
    /// IK from the measured joints.
    gap_cycles: u64,
    measured_joints: Vec<f64>,
    have_state: bool,
    /// Task cycle of the newest setpoint solved.
    last_run_cycle: Option<i64>,
    /// The references sent, by task cycle, to send again on a repeat.
    sent: KeyedRing<ReferenceHeader>,
    failing: bool,
    /// The valid setpoints of one wake, oldest first (capacity: the buffer).
    pending: Vec<SetpointMsg>,
    hist: bus::stats::Histogram<u64>,
    report: Report,
}

impl<P: IkPlugin> Stage for IkStage<'_, P> {
    /// Run without a timer, a wake is always an input.
    fn process(&mut self, _: Wake) -> anyhow::Result<Flow> {
        self.take_states()?;
        self.take_setpoints()?;
        if !self.have_state {
            return Ok(Flow::Continue);
        }
        // In task order: a buffer that overflowed while this IK was stopped
        // may start in the middle of a window the planner sent again.
        self.pending.sort_by_key(|m| m.run_cycle);
        let mut flow = Flow::Continue;
        for i in 0..self.pending.len() {
            let m = self.pending[i];
            let solved_before = self.last_run_cycle.is_some_and(|l| m.run_cycle <= l);
            let step = if solved_before && self.sent.get(m.run_cycle).is_some() {
                self.resend(&m)?
            } else {
                if solved_before {
                    // A task cycle this IK never solved, older than the newest
                    // it did: restart the chain there, from the measured joints.
                    self.report.old_setpoints += 1;
                    self.last_run_cycle = None;
                }
                self.solve(&m)?
            };
            if step == Flow::Stop {
                flow = Flow::Stop;
            }
        }
        Ok(flow)
    }
}

impl<P: IkPlugin> IkStage<'_, P> {
    /// Drains the states: the newest well-formed one's joints are the
    /// measured joints.
    fn take_states(&mut self) -> Result<(), Mismatch> {
        let n = self.measured_joints.len();
        let (guard, measured_joints, have_state, bad) = (
            &self.guard,
            &mut self.measured_joints,
            &mut self.have_state,
            &mut self.report.bad_inputs,
        );
        let mut mismatch = None;
        self.state
            .drain(|h, payload| match guard.state(h, payload) {
                Ok(true) => {
                    measured_joints.copy_from_slice(&payload[..n]);
                    *have_state = true;
                }
                Ok(false) => *bad += 1,
                Err(e) => mismatch = Some(e),
            });
        mismatch.map_or(Ok(()), Err)
    }

    /// Drains the setpoints: the valid ones of this wake into `pending`.
    fn take_setpoints(&mut self) -> Result<(), Mismatch> {
        let (guard, pending, bad) = (&self.guard, &mut self.pending, &mut self.report.bad_inputs);
        pending.clear();
        let mut mismatch = None;
        self.setpoints.drain(|m| match guard.setpoint(m) {
            // At most the subscriber's buffer arrives per wake; the capacity is that.
            Ok(true) if pending.len() < pending.capacity() => pending.push(*m),
            Ok(true) => {}
            Ok(false) => *bad += 1,
            Err(e) => mismatch = Some(e),
        });
        mismatch.map_or(Ok(()), Err)
    }

    /// Sends again the reference of a task cycle already solved, with the
    /// repeat's stamps.
    fn resend(&mut self, m: &SetpointMsg) -> anyhow::Result<Flow> {
        let n = self.measured_joints.len();
        let Some((h, values)) = self.sent.get(m.run_cycle) else {
            return Ok(Flow::Continue);
        };
        let mut header = *h;
        header.stamps = m.stamps;
        header.stamps.ik_ns = now_ns();
        header.cycle = m.cycle;
        header.since_cycle = m.since_cycle;
        header.flags |= flags::REPEAT;
        // Nothing was solved for it: its start is its send (safety::lead).
        header.compute_ns = 0;
        self.reference.send(3 * n, |payload| {
            payload.copy_from_slice(values);
            header
        })?;
        self.report.resent_references += 1;
        Ok(Flow::Continue)
    }

    /// Solves `m`, a task cycle after the last one solved, and sends its reference.
    fn solve(&mut self, m: &SetpointMsg) -> anyhow::Result<Flow> {
        let n = self.measured_joints.len();
        let started = now_ns();
        // The task time since the last solved setpoint: one period, or more
        // after a gap (q̈_ref is a difference over it).
        let periods = self.last_run_cycle.map_or(1, |c| (m.run_cycle - c).max(1));
        let elapsed = self.dt * periods as f64;
        // Start (or restart after a gap) from the arm's measured joints.
        if self
            .last_run_cycle
            .is_none_or(|c| m.run_cycle > c + self.gap_cycles as i64)
        {
            self.report.resets += 1;
            self.plugin.reset(&self.measured_joints);
        }
        self.last_run_cycle = Some(m.run_cycle);
        let sp = setpoint_of(m, self.default_structure);
        // Solved in place, into the loaned sample: [q_ref | q̇_ref | q̈_ref].
        let mut loan = self.reference.loan(3 * n)?;
        let (q, rest) = loan.payload_mut().split_at_mut(n);
        let (qd, qdd) = rest.split_at_mut(n);
        let solved = self.plugin.solve(&sp, elapsed, q, qd, qdd);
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
        let compute_ns = now_ns().saturating_sub(started);
        self.report.max_compute_ns = self.report.max_compute_ns.max(compute_ns);
        let _ = self.hist.record(compute_ns.max(1));
        let mut header = ReferenceHeader {
            cycle: m.cycle,
            since_cycle: m.since_cycle,
            run_cycle: m.run_cycle,
            config_hash: self.guard.config_hash(),
            stamps: m.stamps,
            links: n as u32,
            flags: m.flags & (flags::DONE | flags::REPEAT),
            solver: P::CODE,
            _reserved: 0,
            compute_ns,
        };
        header.stamps.ik_ns = now_ns();
        // Kept for a repeat of this task cycle, then sent.
        self.sent.insert(m.run_cycle, header, loan.payload());
        loan.send(header)?;
        self.report.cycles += 1;
        Ok(if m.flags & flags::DONE != 0 {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }
}

/// The solver's setpoint for a setpoint message: its shape hint when it has
/// one (and a valid one), `default_structure` otherwise.
pub fn setpoint_of(m: &SetpointMsg, default_structure: Structure) -> Setpoint {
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
        .unwrap_or(default_structure)
    } else {
        default_structure
    };
    Setpoint {
        position: Vector2::new(m.position[0], m.position[1]),
        velocity: Vector2::new(m.velocity[0], m.velocity[1]),
        acceleration: Vector2::new(m.acceleration[0], m.acceleration[1]),
        structure,
        line: ShapeParams::new(0.0, 0.0, m.line[0]).with_bend(m.bend[0]),
        line_rates: ShapeParams::new(0.0, 0.0, m.line[1]).with_bend(m.bend[1]),
        line_accelerations: ShapeParams::new(0.0, 0.0, m.line[2]).with_bend(m.bend[2]),
    }
}
