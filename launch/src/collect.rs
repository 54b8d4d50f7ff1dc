//! The last step of `polyarm run`: once every process is gone, the
//! reports they wrote, the recording read back, the figures drawn from it,
//! all merged into the summary, which is written and printed.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use config::Role;
use serde_json::Value;

use crate::args::RunArgs;
use crate::folder::RunFiles;
use crate::prepare::Prepared;
use crate::reports::{read_json, Reports};
use crate::start::Launched;
use crate::supervisor::Supervised;

/// What the recording gave the summary: the files worth opening, the
/// recorder's report with the tracking read back, and why a figure failed.
struct ReadBack {
    files: Vec<PathBuf>,
    recorded: Value,
    figure_error: Option<String>,
}

/// Waits for the recorder, cleans the namespace, merges the summary, writes
/// and prints it; exit code 0 if it says ok, 1 otherwise.
///
/// # Errors
/// The summary cannot be written.
pub fn collect(
    args: &RunArgs,
    prepared: &Prepared,
    files: &RunFiles,
    launched: Launched,
    supervised: Supervised,
) -> anyhow::Result<ExitCode> {
    let Prepared {
        config,
        task,
        plan,
        plan_ms,
    } = prepared;
    let wall_s = launched.started.elapsed().as_secs_f64();
    if let Some(mut child) = launched.recorder {
        crate::recorder::await_observer(&mut child);
    }
    if let Some(mut live) = launched.live {
        crate::recorder::await_observer(&mut live.child);
    }
    // Every child is gone: remove what the namespace holds in /dev/shm and /tmp/iceoryx2.
    let namespace = bus::Namespace::of(config);
    if let Err(e) = namespace.clean() {
        eprintln!("warning: cleaning namespace '{}': {e}", config.namespace);
    }
    let reports = Reports::read(&files.dir);
    let read_back = read_back(
        args,
        prepared,
        files,
        launched.recording.as_deref(),
        &reports,
    );
    let mut summary = crate::summary::merge(&crate::summary::RunInfo {
        files: &read_back.files,
        figure_error: read_back.figure_error.as_deref(),
        plan_ms: *plan_ms,
        wall_s,
        wait: config.node.wait.name(),
        floor: args.floor,
        search: plan.search.as_ref(),
        task: &task.name,
        ik: launched.ik_name,
        links: config.links,
        rate_hz: config.rate_hz,
        namespace: &namespace,
        profile: args.profile,
        run_dir: &files.dir,
        failure: supervised.failure.as_deref(),
        faults: &supervised.faults,
        exits: &supervised.exits,
        footprint: &supervised.footprint,
        recording: &read_back.recorded,
        reports: &reports,
        roles: &launched.roles,
        link: &read_json(&files.dir.join("link.json")),
    });
    if args.live.is_some() {
        summary["live"] = read_json(&files.dir.join("viewer.json"));
    }
    write_and_print(args, &files.dir, &summary)
}

/// The recording's summary and the figures drawn from the record and the
/// plan; a figure that fails is a problem of the report, not of the run, so
/// it is named and the run still counts.
fn read_back(
    args: &RunArgs,
    prepared: &Prepared,
    files: &RunFiles,
    recording: Option<&Path>,
    reports: &Reports,
) -> ReadBack {
    let config = &prepared.config;
    let mut out = ReadBack {
        files: vec![files.dir.join("summary.json"), files.task.clone()],
        recorded: Value::Null,
        figure_error: None,
    };
    let Some(path) = recording else {
        return out;
    };
    let opened = record::Recording::open(path);
    out.recorded = crate::recorder::recording_summary(
        &read_json(&files.dir.join("recorder.json")),
        opened.as_ref().ok(),
    );
    match opened {
        Ok(rec) => {
            out.files.push(path.to_path_buf());
            let traced = reports.of(Role::ArmSim)["trace_rows"].as_u64().unwrap_or(0) > 0;
            if !args.no_figures && traced {
                let drawn = rec.traces().and_then(|rows| {
                    let record = crate::figures::Record::from_traces(&rows, config.period_s());
                    crate::figures::draw_all(
                        &files.dir,
                        &prepared.plan,
                        &record,
                        &config.velocity_limits(),
                    )
                });
                match drawn {
                    Ok(paths) => out.files.extend(paths),
                    Err(e) => out.figure_error = Some(format!("{e:#}")),
                }
            }
        }
        Err(e) => out.figure_error = Some(format!("no recording to draw from: {e:#}")),
    }
    out
}

/// Writes `summary.json` (and `--summary`), prints the summary as text or
/// JSON, and answers its verdict as the exit code.
fn write_and_print(args: &RunArgs, run_dir: &Path, summary: &Value) -> anyhow::Result<ExitCode> {
    std::fs::write(
        run_dir.join("summary.json"),
        serde_json::to_string_pretty(summary)?,
    )?;
    if let Some(path) = &args.summary {
        std::fs::write(path, serde_json::to_string_pretty(summary)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(summary)?);
    } else if !args.quiet {
        print!("{}", crate::summary::human(summary));
    }
    let ok = summary["ok"].as_bool().unwrap_or(false);
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
