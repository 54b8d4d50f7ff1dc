//! `polyarm record` and `polyarm export`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::bail;
use record::Recording;
use serde_json::Value;

/// `polyarm record --namespace NS --out FILE`.
#[derive(Debug, clap::Parser)]
pub struct RecordArgs {
    /// Namespace of the running stack.
    #[arg(long, default_value = "main")]
    pub namespace: String,
    /// The stack's configuration (the run folder's `stack.toml`): its limits
    /// give the margins channel, and it is attached for replay.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The task file (the run folder's `task.toml`): attached for replay,
    /// and its obstacles and inspection points drawn in the scene channels.
    #[arg(long)]
    pub task: Option<PathBuf>,
    /// The MCAP file to write.
    #[arg(long, default_value = "record.mcap")]
    pub out: PathBuf,
}

/// Attaches to a running stack until it is done, Ctrl-C, or arm_sim is gone.
pub fn record(args: RecordArgs) -> anyhow::Result<ExitCode> {
    let report = args.out.with_extension("recorder.json");
    let mut argv: Vec<std::ffi::OsString> = vec![
        "recorder".into(),
        "--report".into(),
        report.clone().into_os_string(),
        "--namespace".into(),
        args.namespace.clone().into(),
        "--out".into(),
        args.out.clone().into_os_string(),
    ];
    if let Some(c) = &args.config {
        argv.push("--config".into());
        argv.push(c.clone().into_os_string());
        argv.push("--attach".into());
        argv.push(c.clone().into_os_string());
    }
    if let Some(t) = &args.task {
        argv.push("--attach".into());
        argv.push(t.clone().into_os_string());
        argv.push("--task".into());
        argv.push(t.clone().into_os_string());
    }
    use clap::Parser;
    let result = record::node::run(record::node::Args::parse_from(argv));
    // The stack may have ended first: the last one out removes the files.
    let _ = bus::Namespace::local(&args.namespace).clean();
    if result.is_ok() {
        let rec = Recording::open(&args.out)?;
        let counts = rec.counts()?;
        let r: Value = std::fs::read_to_string(&report)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null);
        eprintln!(
            "polyarm: recorded {} messages from namespace '{}' into {} (state gaps {}, trace gaps {}; report {})",
            counts.values().sum::<u64>(),
            args.namespace,
            args.out.display(),
            r["state_gaps"],
            r["trace_gaps"],
            report.display()
        );
    }
    Ok(bus::node::exit_code(result))
}

/// `polyarm export FILE.mcap --csv [--out joints.csv]`.
#[derive(Debug, clap::Parser)]
pub struct ExportArgs {
    /// A recording (`run.mcap`).
    pub file: PathBuf,
    /// Write `/arm/trace` as CSV, one row per running tick (the only export so far).
    #[arg(long)]
    pub csv: bool,
    /// Where; `joints.csv` beside the recording otherwise.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn export(args: ExportArgs) -> anyhow::Result<ExitCode> {
    if !args.csv {
        bail!("say what to export: --csv");
    }
    let rec = Recording::open(&args.file)?;
    let rows = rec.traces()?;
    let out = args.out.unwrap_or_else(|| {
        args.file
            .parent()
            .unwrap_or(Path::new("."))
            .join("joints.csv")
    });
    let written = record::read::write_csv(&rows, &out)?;
    eprintln!(
        "polyarm: {written} rows of {} into {}",
        args.file.display(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}
