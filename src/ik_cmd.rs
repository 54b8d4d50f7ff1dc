//! `polyarm ik`: solve one target and print it.

use std::process::ExitCode;

use clap::Args;
use config::IkSolver;
use ik::solve_once;
use kinematics::{Arm, Structure};
use nalgebra::Vector2;

#[derive(Debug, Args)]
pub struct IkArgs {
    /// Number of links n (2–1024).
    #[arg(long)]
    links: usize,
    /// Link length l, metres.
    #[arg(long, default_value_t = 1.0)]
    length: f64,
    /// Target tip position "X,Y" in metres.
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    target: Vector2<f64>,
    /// Structure: P6, Pbar6, P3L2, L2P3, L2Pbar3, … (default P_N).
    #[arg(long)]
    structure: Option<Structure>,
    /// Absolute line direction θ_rk, rad (structures with a line).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    line_angle: f64,
    #[arg(long, value_enum, default_value_t = IkSolver::Polygon)]
    solver: IkSolver,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

fn parse_point(text: &str) -> Result<Vector2<f64>, String> {
    let (x, y) = text
        .split_once(',')
        .ok_or_else(|| format!("'{text}' is not X,Y"))?;
    let parse = |s: &str| {
        s.trim()
            .parse::<f64>()
            .map_err(|e| format!("'{s}' in '{text}': {e}"))
    };
    Ok(Vector2::new(parse(x)?, parse(y)?))
}

/// Exit 0 on success, 2 on any input the solver refuses (one line on stderr).
pub fn run(args: IkArgs) -> anyhow::Result<ExitCode> {
    let fail = |msg: String| {
        eprintln!("error: {msg}");
        Ok(ExitCode::from(2))
    };
    let arm = match Arm::new(args.links, args.length) {
        Ok(a) => a,
        Err(e) => return fail(e.to_string()),
    };
    let structure = match args.structure {
        Some(s) => s,
        None => Structure::arc(args.links, false)?,
    };
    let solution = match solve_once(&arm, args.solver, &structure, args.target, args.line_angle) {
        Ok(s) => s,
        Err(e) => return fail(e.to_string()),
    };
    if args.json {
        println!("{}", serde_json::to_string(&solution)?);
    } else {
        let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.12}"));
        println!(
            "solver {}  structure {}  alpha {}  theta_rm {}  theta_rk {}",
            solution.solver,
            solution.structure.as_deref().unwrap_or("-"),
            opt(solution.alpha),
            opt(solution.theta_rm),
            opt(solution.theta_rk)
        );
        println!(
            "tip ({:.12}, {:.12})  error {:.3e} m  iterations {}  converged {}",
            solution.tip[0],
            solution.tip[1],
            solution.error,
            solution.iterations,
            solution.converged
        );
        let joints: Vec<String> = solution.joints.iter().map(|q| format!("{q:.9}")).collect();
        println!("joints [{}]", joints.join(", "));
    }
    Ok(ExitCode::SUCCESS)
}
