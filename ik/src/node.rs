//! The IK process: wakes on each setpoint and publishes the joint reference.

use bus::iceoryx2::prelude::*;
use bus::messages::{flags, ReferenceHeader};
use bus::node::{deadline, finish, init_logging, progression, waitset, CommonArgs};
use bus::time::now_ns;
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
    let ws = waitset("ik")?;
    let sp_guard = ws
        .attach_deadline(&setpoints.listener, deadline(&config))
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
    let state_guard = ws
        .attach_notification(&state.listener)
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
    tracing::info!(solver = config.ik.solver.name(), namespace = %ns, "ik up");

    let mut active = match config.ik.solver {
        IkSolver::Polygon => Active::Polygon(PolygonIk::new(&arm)),
        IkSolver::Pinv => Active::Pinv(PinvIk::new(&arm)),
    };
    let default_structure = Structure::arc(n, false)?;
    let mut measured = vec![0.0; n];
    let mut have_state = false;
    let mut last_cycle: Option<u64> = None;
    let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut report = Report {
        solver: config.ik.solver.name(),
        ..Default::default()
    };
    let mut failing = false;
    let mut failure: Option<anyhow::Error> = None;
    let mut hist = bus::stats::latency_histogram();
    let mut waiter = bus::wait::Waiter::new(&config);
    report.realtime = bus::node::apply_realtime(&config, 0, 80);
    let floor = config.node.floor;

    let result = waiter.run(&ws, |id| {
        if id.has_event_from(&state_guard) {
            state.drain(|_, payload| {
                if payload.len() >= n {
                    measured.copy_from_slice(&payload[..n]);
                    have_state = true;
                }
            });
            return CallbackProgression::Continue;
        }
        if id.has_missed_deadline(&sp_guard) {
            tracing::debug!("no setpoint within the deadline");
            return CallbackProgression::Continue;
        }
        if !id.has_event_from(&sp_guard) {
            return CallbackProgression::Continue;
        }
        let mut stop = false;
        setpoints.drain(|m| {
            if stop {
                return;
            }
            if m.config_hash != config_hash {
                failure = Some(anyhow::anyhow!(
                    "config mismatch: planner runs stack hash {:016x}, ik {:016x}",
                    m.config_hash,
                    config_hash
                ));
                stop = true;
                return;
            }
            if !have_state {
                return;
            }
            let started = now_ns();
            // Start (or restart after a gap) from the arm's measured joints.
            let fresh = last_cycle.is_none_or(|c| m.cycle > c + gap_cycles);
            if fresh {
                report.resets += 1;
                match &mut active {
                    Active::Polygon(ik) => ik.reset_to(&measured),
                    Active::Pinv(ik) => ik.reset_to(&measured),
                }
            }
            last_cycle = Some(m.cycle);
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
            let sp = Setpoint {
                position: Vector2::new(m.position[0], m.position[1]),
                velocity: Vector2::new(m.velocity[0], m.velocity[1]),
                acceleration: Vector2::new(m.acceleration[0], m.acceleration[1]),
                structure,
                line: ShapeParams::new(0.0, 0.0, m.line[0]).with_bend(m.bend[0]),
                line_rates: ShapeParams::new(0.0, 0.0, m.line[1]).with_bend(m.bend[1]),
                line_accelerations: ShapeParams::new(0.0, 0.0, m.line[2]).with_bend(m.bend[2]),
            };
            let solved = match &mut active {
                // The floor copies its input forward: the setpoint into q, no solve.
                _ if floor => {
                    q.fill(0.0);
                    q[0] = sp.position.x;
                    q[1] = sp.position.y;
                    Ok(())
                }
                Active::Polygon(ik) => ik.solve_into(&sp, &mut q, &mut qd, &mut qdd),
                Active::Pinv(ik) => ik.solve_into(&sp, dt, &mut q, &mut qd, &mut qdd),
            };
            if let Err(e) = solved {
                report.failed_cycles += 1;
                if !failing {
                    tracing::warn!(
                        cycle = m.cycle,
                        "ik cannot solve this setpoint, sending nothing: {e}"
                    );
                    failing = true;
                }
                return;
            }
            failing = false;
            let compute_ns = now_ns().saturating_sub(started);
            report.max_compute_ns = report.max_compute_ns.max(compute_ns);
            let _ = hist.record(compute_ns.max(1));
            let sent = reference.send(3 * n, |payload| {
                payload[..n].copy_from_slice(&q);
                payload[n..2 * n].copy_from_slice(&qd);
                payload[2 * n..].copy_from_slice(&qdd);
                let mut stamps = m.stamps;
                stamps.ik_ns = now_ns();
                ReferenceHeader {
                    cycle: m.cycle,
                    run_cycle: m.run_cycle,
                    config_hash,
                    stamps,
                    links: n as u32,
                    flags: m.flags & flags::DONE,
                    solver: config.ik.solver.code(),
                    _reserved: 0,
                    compute_ns,
                }
            });
            if let Err(e) = sent {
                failure = Some(e.into());
                stop = true;
                return;
            }
            report.cycles += 1;
            if m.flags & flags::DONE != 0 {
                stop = true;
            }
        });
        progression(stop)
    });
    report.compute_ns = bus::stats::Percentiles::of(&hist);
    finish(args.common.report.as_deref(), &report, failure, result)
}
