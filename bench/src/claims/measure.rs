//! The measurement of one n: the test grid through the network, the exact
//! inverse and the pseudo-inverse, their precision and their time.

use std::f64::consts::PI;
use std::hint::black_box;
use std::time::Instant;

use ik::{IkPlugin, Network, NnIk};
use ik::{PinvIk, PolygonIk, Setpoint};
use kinematics::polygon::chord_length;
use kinematics::{Arm, Damping, PositionSettings, PseudoInverse, ShapeParams, Structure};
use nalgebra::Vector2;

use super::{Claims, ErrorStats, MethodClaims};

#[derive(Default)]
struct Acc {
    max: f64,
    sum_sq: f64,
    count: usize,
}

impl Acc {
    fn add(&mut self, e: f64) {
        self.max = self.max.max(e);
        self.sum_sq += e * e;
        self.count += 1;
    }
    fn stats(&self) -> ErrorStats {
        ErrorStats {
            max: self.max,
            rms: (self.sum_sq / self.count.max(1) as f64).sqrt(),
            count: self.count,
        }
    }
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// The test grid: (m, α, θ_rm, tip).
fn grid(links: usize) -> Vec<(usize, f64, f64, Vector2<f64>)> {
    let mut out = Vec::new();
    for m in 2..=links {
        for ai in 0..199 {
            let alpha = -0.995 + 0.01 * ai as f64;
            let r = chord_length(m, 1.0, alpha);
            for ti in 0..72 {
                let theta = (2.5 + 5.0 * ti as f64).to_radians();
                out.push((m, alpha, theta, r * Vector2::new(theta.cos(), theta.sin())));
            }
        }
    }
    out
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median over `repeats` passes of the mean time per item of `pass`.
fn time_per_item(repeats: usize, items: usize, mut pass: impl FnMut()) -> f64 {
    let times = (0..repeats.max(1))
        .map(|_| {
            let t = Instant::now();
            pass();
            t.elapsed().as_nanos() as f64 / items.max(1) as f64
        })
        .collect();
    median(times)
}

/// The Fig. 6 circle scaled to n (centre (1, 1)·n/3, radius 0.5·n/3, 3 s a
/// turn, 1 ms cycles), as P_n setpoints.
fn circle(links: usize) -> Vec<Setpoint> {
    let scale = links as f64 / 3.0;
    let w = 2.0 * PI / 3.0;
    (0..3000)
        .map(|c| {
            let phi = w * c as f64 * 1e-3;
            let (s, co) = phi.sin_cos();
            let r = 0.5 * scale;
            Setpoint {
                position: Vector2::new(1.0, 1.0) * scale + r * Vector2::new(co, s),
                velocity: r * w * Vector2::new(-s, co),
                acceleration: -r * w * w * Vector2::new(co, s),
                structure: Structure::arc(links, false).expect("n ≥ 2"),
                line: ShapeParams::default(),
                line_rates: ShapeParams::default(),
                line_accelerations: ShapeParams::default(),
            }
        })
        .collect()
}

/// Median per-cycle time of a plugin along the circle.
fn cycle_time<P: IkPlugin>(mut ik: P, arm: &Arm, path: &[Setpoint], repeats: usize) -> f64 {
    let n = arm.links();
    let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut start = vec![0.0; n];
    let s = path[0].structure;
    if let Ok(p) = s.inverse(arm.link_length(), path[0].position, 0.0) {
        let _ = s.joint_angles_into(&p, &mut start);
    }
    time_per_item(repeats, path.len(), || {
        ik.reset(&start);
        for sp in path {
            let _ = black_box(ik.solve(sp, 1e-3, &mut q, &mut qd, &mut qdd));
        }
    })
}

/// The arc of every m ≤ n (m < 2 as 2), and an arm of m links for its tip.
struct Arcs {
    arcs: Vec<Structure>,
    arms: Vec<Arm>,
}

impl Arcs {
    fn new(links: usize) -> anyhow::Result<Self> {
        Ok(Self {
            arcs: (0..=links)
                .map(|m| Structure::arc(m.max(2), false))
                .collect::<Result<_, _>>()?,
            arms: (0..=links)
                .map(|m| Arm::new(m.max(2), 1.0))
                .collect::<Result<_, _>>()?,
        })
    }

    /// Precision of an arc inverse over the grid: α, θ_rm and the tip
    /// through the calculator (an unsolved point counts as an infinite tip error).
    fn errors(
        &self,
        points: &[(usize, f64, f64, Vector2<f64>)],
        joints: &mut [f64],
        solve: &mut dyn FnMut(usize, Vector2<f64>) -> Option<ShapeParams>,
    ) -> (ErrorStats, ErrorStats, ErrorStats) {
        let (mut a, mut t, mut tip) = (Acc::default(), Acc::default(), Acc::default());
        for &(m, alpha, theta, target) in points {
            let Some(p) = solve(m, target) else {
                tip.add(f64::INFINITY);
                continue;
            };
            a.add((p.extension - alpha).abs());
            t.add(wrap(p.rotation - theta).abs());
            let q = &mut joints[..m];
            if self.arcs[m].joint_angles_into(&p, q).is_ok() {
                tip.add((self.arms[m].tip(q) - target).norm());
            }
        }
        (a.stats(), t.stats(), tip.stats())
    }
}

/// The pseudo-inverse on the whole arm, from the half-2n-gon.
struct Pinv {
    solver: PseudoInverse,
    rest: Vec<f64>,
    settings: PositionSettings,
    scratch: Vec<f64>,
}

/// What the pseudo-inverse did on its points.
struct PinvPrecision {
    tip: Acc,
    not_converged: usize,
    iterations: Vec<f64>,
}

impl Pinv {
    fn new(arm: Arm) -> anyhow::Result<Self> {
        let links = arm.links();
        let mut rest = vec![0.0; links];
        Structure::arc(links, false)?.joint_angles_into(&ShapeParams::default(), &mut rest)?;
        Ok(Self {
            solver: PseudoInverse::new(arm, Damping::for_link_length(1.0)),
            rest,
            settings: PositionSettings {
                tolerance: 1e-12,
                ..PositionSettings::default()
            },
            scratch: vec![0.0; links],
        })
    }

    /// Solves each target from the rest shape; within 1e-9 m counts as converged.
    fn precision(
        &mut self,
        arm: &Arm,
        targets: &[Vector2<f64>],
        joints: &mut [f64],
    ) -> PinvPrecision {
        let mut out = PinvPrecision {
            tip: Acc::default(),
            not_converged: 0,
            iterations: Vec::new(),
        };
        for target in targets {
            joints.copy_from_slice(&self.rest);
            match self.solver.solve_position_into(
                *target,
                &self.settings,
                joints,
                &mut self.scratch,
            ) {
                Ok(solved) => {
                    let e = (arm.tip(joints) - target).norm();
                    if e > 1e-9 {
                        out.not_converged += 1;
                    }
                    out.tip.add(e);
                    out.iterations.push(f64::from(solved.iterations));
                }
                Err(_) => {
                    out.not_converged += 1;
                    out.tip.add(f64::INFINITY);
                }
            }
        }
        out
    }

    /// Median time of one solve over `targets`, ns.
    fn one_shot(&mut self, repeats: usize, targets: &[Vector2<f64>], joints: &mut [f64]) -> f64 {
        time_per_item(repeats, targets.len(), || {
            for target in targets {
                joints.copy_from_slice(&self.rest);
                let _ = black_box(self.solver.solve_position_into(
                    black_box(*target),
                    &self.settings,
                    joints,
                    &mut self.scratch,
                ));
            }
        })
    }
}

/// Median time of one inverse, point → joints, for the network and the
/// exact inverse, ns.
fn arc_one_shots(
    nn: &NnIk,
    arcs: &[Structure],
    points: &[(usize, f64, f64, Vector2<f64>)],
    joints: &mut [f64],
    repeats: usize,
) -> (f64, f64) {
    let nn_shot = time_per_item(repeats, points.len(), || {
        for &(m, _, _, target) in points {
            if let Ok(p) = nn.shape(&arcs[m], black_box(target), 0.0, 0.0) {
                let _ = arcs[m].joint_angles_into(&p, &mut joints[..m]);
            }
        }
        black_box(&joints);
    });
    let exact_shot = time_per_item(repeats, points.len(), || {
        for &(m, _, _, target) in points {
            if let Ok(p) = arcs[m].inverse(1.0, black_box(target), 0.0) {
                let _ = arcs[m].joint_angles_into(&p, &mut joints[..m]);
            }
        }
        black_box(&joints);
    });
    (nn_shot, exact_shot)
}

/// Measures the three methods at one n.
///
/// # Errors
/// A weights file that cannot be read or does not cover n.
pub fn measure(
    links: usize,
    weights: Option<&std::path::Path>,
    repeats: usize,
    pinv_every: usize,
) -> anyhow::Result<Claims> {
    let arm = Arm::new(links, 1.0)?;
    let net = Network::for_arm(links, weights)?;
    let nn = NnIk::new(&arm, net.clone())?;
    let points = grid(links);
    let arcs = Arcs::new(links)?;
    let mut joints = vec![0.0; links];

    // Precision of the arc inverse: network and exact.
    let nn_errors = arcs.errors(&points, &mut joints, &mut |m, target| {
        nn.shape(&arcs.arcs[m], target, 0.0, 0.0).ok()
    });
    let exact_errors = arcs.errors(&points, &mut joints, &mut |m, target| {
        arcs.arcs[m].inverse(1.0, target, 0.0).ok()
    });

    // The pseudo-inverse on the whole arm, from the half-2n-gon.
    let mut pinv = Pinv::new(arm)?;
    let pinv_points: Vec<Vector2<f64>> = points
        .iter()
        .step_by(pinv_every.max(1))
        .map(|p| p.3)
        .collect();
    let PinvPrecision {
        tip: pinv_tip,
        not_converged,
        iterations,
    } = pinv.precision(&arm, &pinv_points, &mut joints);

    // Computation: one inverse, point → joints.
    let (nn_shot, exact_shot) = arc_one_shots(&nn, &arcs.arcs, &points, &mut joints, repeats);
    let timed_pinv: Vec<Vector2<f64>> = pinv_points.iter().step_by(10).copied().collect();
    let pinv_shot = pinv.one_shot(repeats, &timed_pinv, &mut joints);

    // Computation: one stack IK cycle along the circle.
    let path = circle(links);
    let nn_cycle = cycle_time(nn.clone(), &arm, &path, repeats);
    let exact_cycle = cycle_time(PolygonIk::new(&arm), &arm, &path, repeats);
    let pinv_cycle = cycle_time(PinvIk::new(&arm), &arm, &path, repeats);

    let shape_parameters = 2;
    Ok(Claims {
        links,
        grid_points: points.len(),
        hidden: net.hidden(),
        sha256: net.sha256().to_string(),
        methods: vec![
            MethodClaims {
                method: "nn",
                alpha_error: Some(nn_errors.0),
                theta_rm_error: Some(nn_errors.1),
                tip_error_m: nn_errors.2,
                control_parameters: shape_parameters,
                stored_parameters: net.parameters(),
                one_shot_ns: nn_shot,
                cycle_ns: nn_cycle,
                not_converged: None,
                median_iterations: None,
            },
            MethodClaims {
                method: "exact",
                alpha_error: Some(exact_errors.0),
                theta_rm_error: Some(exact_errors.1),
                tip_error_m: exact_errors.2,
                control_parameters: shape_parameters,
                stored_parameters: 0,
                one_shot_ns: exact_shot,
                cycle_ns: exact_cycle,
                not_converged: None,
                median_iterations: None,
            },
            MethodClaims {
                method: "pinv",
                alpha_error: None,
                theta_rm_error: None,
                tip_error_m: pinv_tip.stats(),
                control_parameters: links,
                stored_parameters: 0,
                one_shot_ns: pinv_shot,
                cycle_ns: pinv_cycle,
                not_converged: Some(not_converged),
                median_iterations: Some(median(iterations) as u32),
            },
        ],
    })
}
