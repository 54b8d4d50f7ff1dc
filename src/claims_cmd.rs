//! `polyarm claims`: the paper's claims for its network ("fewer control
//! parameters, higher precision and less computation") measured against the
//! exact inverse and the pseudo-inverse, on a test grid that is not in the
//! network's training set.
//!
//! The grid: m = 2..n, α at the midpoints of the training grid
//! (−0.995:0.01:0.985) and θ_rm at the midpoints of its 5° steps (2.5°…357.5°),
//! the arc's tip at l = 1. The network and the exact inverse solve each point
//! for P_m, then the calculator (eqs 6–7) gives joints whose forward kinematics
//! is compared with the point. The pseudo-inverse solves the same points for
//! the whole n-link arm from the half-2n-gon (it has no α or θ_rm).

use std::f64::consts::PI;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use ik::{IkPlugin, Network, NnIk};
use ik::{PinvIk, PolygonIk, Setpoint};
use kinematics::polygon::chord_length;
use kinematics::{Arm, Damping, PositionSettings, PseudoInverse, ShapeParams, Structure};
use nalgebra::Vector2;
use serde::Serialize;

#[derive(Debug, Args)]
pub struct ClaimsArgs {
    /// Arm sizes n, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "3,6,24")]
    links: Vec<usize>,
    /// A weights file to measure instead of the built-in network for each n
    /// (it must cover every n given).
    #[arg(long)]
    nn_weights: Option<PathBuf>,
    /// Timing passes over the grid and the circle; medians are reported.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Every how many grid points the pseudo-inverse solves (1: all of them).
    #[arg(long, default_value_t = 1)]
    pinv_every: usize,
    /// Print JSON instead of the Markdown table.
    #[arg(long)]
    json: bool,
    /// Also write the JSON here.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Max and root-mean-square of a set of errors.
#[derive(Debug, Clone, Copy, Serialize, Default)]
pub struct ErrorStats {
    pub max: f64,
    pub rms: f64,
    pub count: usize,
}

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

/// One method at one n.
#[derive(Debug, Clone, Serialize)]
pub struct MethodClaims {
    pub method: &'static str,
    pub alpha_error: Option<ErrorStats>,
    /// rad, wrapped to (−π, π].
    pub theta_rm_error: Option<ErrorStats>,
    /// m, after the calculator (or the pseudo-inverse's own joints).
    pub tip_error_m: ErrorStats,
    /// Numbers that define the arm's shape: α and θ_rm, or n joint angles.
    pub control_parameters: usize,
    /// Numbers stored to solve: the network's weights and biases.
    pub stored_parameters: usize,
    /// Median time of one inverse from the point to joints, ns.
    pub one_shot_ns: f64,
    /// Median time of one IK cycle (q, q̇, q̈) along the Fig. 6 circle, ns.
    pub cycle_ns: f64,
    /// Pseudo-inverse only: points it did not bring within 1e-9 m in 500 steps.
    pub not_converged: Option<usize>,
    pub median_iterations: Option<u32>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Claims {
    pub links: usize,
    pub grid_points: usize,
    pub hidden: usize,
    pub sha256: String,
    pub methods: Vec<MethodClaims>,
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
    let arcs: Vec<Structure> = (0..=links)
        .map(|m| Structure::arc(m.max(2), false))
        .collect::<Result<_, _>>()?;
    let arc_arms: Vec<Arm> = (0..=links)
        .map(|m| Arm::new(m.max(2), 1.0))
        .collect::<Result<_, _>>()?;
    let mut joints = vec![0.0; links];

    // Precision of the arc inverse: network and exact.
    let mut arc_errors = |solve: &mut dyn FnMut(usize, Vector2<f64>) -> Option<ShapeParams>| {
        let (mut a, mut t, mut tip) = (Acc::default(), Acc::default(), Acc::default());
        for &(m, alpha, theta, target) in &points {
            let Some(p) = solve(m, target) else {
                tip.add(f64::INFINITY);
                continue;
            };
            a.add((p.extension - alpha).abs());
            t.add(wrap(p.rotation - theta).abs());
            let q = &mut joints[..m];
            if arcs[m].joint_angles_into(&p, q).is_ok() {
                tip.add((arc_arms[m].tip(q) - target).norm());
            }
        }
        (a.stats(), t.stats(), tip.stats())
    };
    let nn_errors = arc_errors(&mut |m, target| nn.shape(&arcs[m], target, 0.0, 0.0).ok());
    let exact_errors = arc_errors(&mut |m, target| arcs[m].inverse(1.0, target, 0.0).ok());

    // The pseudo-inverse on the whole arm, from the half-2n-gon.
    let mut rest = vec![0.0; links];
    Structure::arc(links, false)?.joint_angles_into(&ShapeParams::default(), &mut rest)?;
    let mut pinv = PseudoInverse::new(arm, Damping::for_link_length(1.0));
    let settings = PositionSettings {
        tolerance: 1e-12,
        ..PositionSettings::default()
    };
    let mut scratch = vec![0.0; links];
    let (mut pinv_tip, mut not_converged, mut iterations) = (Acc::default(), 0, Vec::new());
    let pinv_points: Vec<Vector2<f64>> = points
        .iter()
        .step_by(pinv_every.max(1))
        .map(|p| p.3)
        .collect();
    for target in &pinv_points {
        joints.copy_from_slice(&rest);
        match pinv.solve_position_into(*target, &settings, &mut joints, &mut scratch) {
            Ok(out) => {
                let e = (arm.tip(&joints) - target).norm();
                if e > 1e-9 {
                    not_converged += 1;
                }
                pinv_tip.add(e);
                iterations.push(f64::from(out.iterations));
            }
            Err(_) => {
                not_converged += 1;
                pinv_tip.add(f64::INFINITY);
            }
        }
    }

    // Computation: one inverse, point → joints.
    let nn_shot = time_per_item(repeats, points.len(), || {
        for &(m, _, _, target) in &points {
            if let Ok(p) = nn.shape(&arcs[m], black_box(target), 0.0, 0.0) {
                let _ = arcs[m].joint_angles_into(&p, &mut joints[..m]);
            }
        }
        black_box(&joints);
    });
    let exact_shot = time_per_item(repeats, points.len(), || {
        for &(m, _, _, target) in &points {
            if let Ok(p) = arcs[m].inverse(1.0, black_box(target), 0.0) {
                let _ = arcs[m].joint_angles_into(&p, &mut joints[..m]);
            }
        }
        black_box(&joints);
    });
    let timed_pinv: Vec<Vector2<f64>> = pinv_points.iter().step_by(10).copied().collect();
    let pinv_shot = time_per_item(repeats, timed_pinv.len(), || {
        for target in &timed_pinv {
            joints.copy_from_slice(&rest);
            let _ = black_box(pinv.solve_position_into(
                black_box(*target),
                &settings,
                &mut joints,
                &mut scratch,
            ));
        }
    });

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

fn sci(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.is_finite() {
        format!("{v:.2e}")
    } else {
        "∞".into()
    }
}

/// The Markdown table: one row per quantity and n, columns NN, exact, pinv.
pub fn table(all: &[Claims]) -> String {
    let mut out = String::from("| n | quantity | NN | exact | pinv |\n|---|---|---|---|---|\n");
    for c in all {
        let [nn, exact, pinv] = [&c.methods[0], &c.methods[1], &c.methods[2]];
        let stat = |m: &MethodClaims, f: &dyn Fn(&MethodClaims) -> Option<ErrorStats>| {
            f(m).map_or("—".to_string(), |s| {
                format!("{} / {}", sci(s.max), sci(s.rms))
            })
        };
        let mut row = |name: &str, cells: [String; 3]| {
            out.push_str(&format!(
                "| {} | {name} | {} | {} | {} |\n",
                c.links, cells[0], cells[1], cells[2]
            ));
        };
        let a = |m: &MethodClaims| m.alpha_error;
        let t = |m: &MethodClaims| m.theta_rm_error;
        let p = |m: &MethodClaims| Some(m.tip_error_m);
        row(
            "α error, max / rms",
            [stat(nn, &a), stat(exact, &a), stat(pinv, &a)],
        );
        row(
            "θ_rm error (rad), max / rms",
            [stat(nn, &t), stat(exact, &t), stat(pinv, &t)],
        );
        row(
            "tip error (m), max / rms",
            [stat(nn, &p), stat(exact, &p), stat(pinv, &p)],
        );
        row(
            "not converged / median iterations",
            [
                "—".into(),
                "—".into(),
                format!(
                    "{} of {} / {}",
                    pinv.not_converged.unwrap_or(0),
                    pinv.tip_error_m.count,
                    pinv.median_iterations.unwrap_or(0)
                ),
            ],
        );
        row(
            "control parameters / stored parameters",
            [nn, exact, pinv]
                .map(|m| format!("{} / {}", m.control_parameters, m.stored_parameters)),
        );
        row(
            "one inverse, point → joints (ns, median)",
            [nn, exact, pinv].map(|m| format!("{:.0}", m.one_shot_ns)),
        );
        row(
            "one IK cycle q, q̇, q̈ on the circle (ns, median)",
            [nn, exact, pinv].map(|m| format!("{:.0}", m.cycle_ns)),
        );
    }
    out
}

pub fn run(args: ClaimsArgs) -> anyhow::Result<std::process::ExitCode> {
    let mut all = Vec::new();
    for &n in &args.links {
        let started = Instant::now();
        let c = measure(n, args.nn_weights.as_deref(), args.repeats, args.pinv_every)
            .with_context(|| format!("n = {n}"))?;
        eprintln!(
            "polyarm claims: n = {n}: {} grid points in {:.1} s",
            c.grid_points,
            started.elapsed().as_secs_f64()
        );
        all.push(c);
    }
    let json = serde_json::to_string_pretty(&all)?;
    if let Some(path) = &args.out {
        std::fs::write(path, &json).with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        println!("{json}");
    } else {
        print!("{}", table(&all));
    }
    Ok(std::process::ExitCode::SUCCESS)
}
