//! `polyarm search`: the planner's stage search alone, with its cost, for a
//! task with inspection points and no stages (e.g. the bottle). With
//! `--compare` it also runs the arc-first search (no line-first changes, the
//! search before they existed) on the same task, medians of `--repeats` runs.

use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use config::StackConfig;
use kinematics::Arm;
use planner::{Plan, TaskSpec};
use serde_json::json;

#[derive(Debug, Args)]
pub struct SearchArgs {
    /// Task name or TOML file with `inspect` points and no `[[stage]]`.
    #[arg(long, default_value = "bottle")]
    task: String,
    /// Stack config (its velocity limits set the stage durations).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Also run the arc-first search and compare.
    #[arg(long)]
    compare: bool,
    /// Runs per search; the median time is reported.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: SearchArgs) -> anyhow::Result<std::process::ExitCode> {
    let task = TaskSpec::load(&args.task)?;
    if task.inspect.is_empty() || !task.stages.is_empty() {
        bail!(
            "task '{}' has no inspect points or has stages: nothing to search",
            args.task
        );
    }
    let mut overrides = Vec::new();
    if let Some(n) = task.links {
        overrides.push(format!("links={n}"));
    }
    if let Some(l) = task.link_length {
        overrides.push(format!("link_length={l}"));
    }
    let config = StackConfig::load(args.config.as_deref(), &overrides)?;
    let arm = Arm::new(config.links, config.link_length)?;
    let limits = config.velocity_limits();
    let variants: &[bool] = if args.compare {
        &[true, false]
    } else {
        &[task.search.line_first]
    };
    let mut rows = Vec::new();
    for &line_first in variants {
        let mut t = task.clone();
        t.search.line_first = line_first;
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..args.repeats.max(1) {
            let started = Instant::now();
            let plan = Plan::new(&t, arm, &limits, None);
            times.push(started.elapsed().as_secs_f64() * 1e3);
            last = Some(plan);
        }
        times.sort_by(f64::total_cmp);
        let ms = times[times.len() / 2];
        let name = if line_first {
            "line-first and arc-first"
        } else {
            "arc-first only"
        };
        let row = match last.context("no run")? {
            Ok(plan) => {
                let found = plan
                    .search
                    .as_ref()
                    .context("the task's stages did not come from a search")?;
                let structures: Vec<String> = plan
                    .stages
                    .iter()
                    .map(|s| s.end_structure.to_string())
                    .collect();
                json!({
                    "search": name, "found": true, "median_ms": ms,
                    "checked": found.checked, "queued": found.queued,
                    "stages": found.stages, "min_clearance_m": found.min_clearance_m,
                    "structures": structures,
                })
            }
            Err(e) => {
                json!({ "search": name, "found": false, "median_ms": ms, "error": e.to_string() })
            }
        };
        rows.push(row);
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        for r in &rows {
            if r["found"] == true {
                println!(
                    "{}: {} stages ({}), {} motions checked, {} queued, clearance ≥ {:.3} m, {:.0} ms (median of {})",
                    r["search"].as_str().unwrap_or(""),
                    r["stages"],
                    r["structures"].as_array().map(|a| a.iter().filter_map(|s| s.as_str()).collect::<Vec<_>>().join(" → ")).unwrap_or_default(),
                    r["checked"], r["queued"],
                    r["min_clearance_m"].as_f64().unwrap_or(f64::NAN),
                    r["median_ms"].as_f64().unwrap_or(f64::NAN),
                    args.repeats.max(1),
                );
            } else {
                println!(
                    "{}: no sequence: {}",
                    r["search"].as_str().unwrap_or(""),
                    r["error"].as_str().unwrap_or("")
                );
            }
        }
    }
    Ok(std::process::ExitCode::SUCCESS)
}
