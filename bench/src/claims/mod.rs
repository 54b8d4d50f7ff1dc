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
//!
//! [`measure`] measures one n; [`table`] writes them all as Markdown.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use serde::Serialize;

mod measure;

pub use measure::measure;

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
