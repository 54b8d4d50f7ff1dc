//! `polyarm replay run.mcap --ik pinv`: the recorded setpoints through
//! another IK and the safety filter, offline and faster than real time, and a
//! per-cycle comparison with what the recorded IK did. Both IKs get the same
//! input: the planner's setpoints, and the arm's states as they were.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{anyhow, Context};
use bus::messages::flags;
use config::IkSolver;
use config::StackConfig;
use ik::IkPlugin;
use ik::{PinvIk, PolygonIk};
use kinematics::{Arm, Structure};
use record::channels::{Channel, CommandJson, ReferenceJson, SetpointJson, StateJson};
use record::Recording;
use safety::cycle::FilterCycle;
use safety::Outcome;
use serde_json::json;

#[derive(Debug, clap::Parser)]
pub struct ReplayArgs {
    /// A recording made by `polyarm run` (it carries `stack.toml` and `task.toml`).
    pub file: PathBuf,
    /// The IK to replay the setpoints through.
    #[arg(long, value_enum)]
    pub ik: IkSolver,
    /// The per-cycle comparison (CSV); `replay-<ik>.csv` beside the recording otherwise.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Through live processes: the IK and safety as real processes, fed the
    /// recorded states and setpoints at their recorded times (slower: real
    /// time), recorded into `replay-<ik>-live/run.mcap`.
    #[arg(long)]
    pub realtime: bool,
}

/// One task cycle of the comparison.
struct Row {
    run_cycle: i64,
    /// max_i |q_ref,i(replayed) − q_ref,i(recorded)|, rad.
    joint_diff: f64,
    tip_err_recorded: f64,
    tip_err_replayed: f64,
    qp_recorded: Option<bool>,
    qp_replayed: Option<bool>,
    compute_recorded_ns: u64,
    compute_replayed_ns: u64,
}

/// Replayed references by task cycle: `[q_ref | q̇_ref | q̈_ref]` and the IK's time, ns.
type Replayed = BTreeMap<i64, (Vec<f64>, u64)>;

/// The recorded input of an offline replay.
struct Offline<'a> {
    first_setpoint: &'a BTreeMap<i64, &'a SetpointJson>,
    first_reference: &'a BTreeMap<i64, &'a ReferenceJson>,
    states: &'a [StateJson],
    default_structure: Structure,
    /// The IK's restart rule: a setpoint this far after the last one resets it.
    gap_cycles: i64,
    dt: f64,
}

impl Offline<'_> {
    /// The setpoints in task order through `plugin`, as the IK process runs
    /// it: reset from the joints it had measured, then one solve per setpoint.
    fn solve<P: IkPlugin>(&self, mut plugin: P) -> Replayed {
        let n = self.default_structure.links();
        let mut replayed = BTreeMap::new();
        let mut last: Option<i64> = None;
        for (&r, sp) in self.first_setpoint {
            // The newest state the IK had when it solved this setpoint.
            let when = self
                .first_reference
                .get(&r)
                .map_or(sp.stamps.planner_ns, |x| x.stamps.ik_ns);
            let newer = self.states.partition_point(|s| s.stamps.state_ns <= when);
            let measured = &self.states[newer.saturating_sub(1)];
            if last.is_none_or(|l| r > l + self.gap_cycles) {
                plugin.reset(&measured.q);
            }
            let periods = last.map_or(1, |l| (r - l).max(1));
            last = Some(r);
            let setpoint = ik::node::setpoint_of(&sp.to_msg(), self.default_structure);
            let mut out = vec![0.0; 3 * n];
            let started = Instant::now();
            let (q, rest) = out.split_at_mut(n);
            let (qd, qdd) = rest.split_at_mut(n);
            let solved = plugin.solve(&setpoint, self.dt * periods as f64, q, qd, qdd);
            let ns = started.elapsed().as_nanos() as u64;
            if solved.is_ok() {
                replayed.insert(r, (out, ns));
            }
        }
        replayed
    }
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// What a recording holds for a replay: the stack and task it ran, and the
/// messages of the loop.
struct Recorded {
    config: StackConfig,
    task_text: String,
    arm: Arm,
    scene: scene::Scene,
    states: Vec<StateJson>,
    setpoints: Vec<SetpointJson>,
    references: Vec<ReferenceJson>,
    commands: Vec<CommandJson>,
}

impl Recorded {
    fn load(rec: &Recording, file: &std::path::Path) -> anyhow::Result<Self> {
        let text = |name: &str| -> anyhow::Result<String> {
            String::from_utf8(rec.attachment(name)?).map_err(|e| anyhow!("{name}: {e}"))
        };
        let config =
            StackConfig::from_toml(&text("stack.toml")?).context("the recorded stack.toml")?;
        let task_text = text("task.toml")?;
        let task = scene::TaskSpec::parse("task.toml", &task_text)?;
        let arm = Arm::new(config.links, config.link_length)?;
        let scene = scene::Scene::new(&task, arm)?;
        let states: Vec<StateJson> = rec.messages(Channel::State)?;
        let setpoints: Vec<SetpointJson> = rec.messages(Channel::Setpoint)?;
        let references: Vec<ReferenceJson> = rec.messages(Channel::Reference)?;
        let commands: Vec<CommandJson> = rec.messages(Channel::Command)?;
        if setpoints.is_empty() || states.is_empty() {
            anyhow::bail!("{}: no setpoints or states to replay", file.display());
        }
        Ok(Self {
            config,
            task_text,
            arm,
            scene,
            states,
            setpoints,
            references,
            commands,
        })
    }

    /// The first setpoint and reference of every task cycle (a resent one repeats it).
    fn firsts(&self) -> (BTreeMap<i64, &SetpointJson>, BTreeMap<i64, &ReferenceJson>) {
        let mut first_setpoint: BTreeMap<i64, &SetpointJson> = BTreeMap::new();
        for s in &self.setpoints {
            first_setpoint.entry(s.run_cycle).or_insert(s);
        }
        let mut first_reference: BTreeMap<i64, &ReferenceJson> = BTreeMap::new();
        for r in &self.references {
            first_reference.entry(r.run_cycle).or_insert(r);
        }
        (first_setpoint, first_reference)
    }
}

/// Whether the filter's QP was active, by task cycle, from fresh commands.
fn qp_active<'a>(commands: impl IntoIterator<Item = &'a CommandJson>) -> BTreeMap<i64, bool> {
    let mut qp: BTreeMap<i64, bool> = BTreeMap::new();
    for c in commands {
        if c.flags & flags::STALE == 0 && c.run_cycle >= 0 {
            qp.entry(c.run_cycle)
                .or_insert(c.flags & flags::QP_ACTIVE != 0);
        }
    }
    qp
}

/// What the replayed IK and filter did.
struct Replay {
    replayed: Replayed,
    qp_replayed: BTreeMap<i64, bool>,
    /// With `--realtime`: the live recording and the namespace it ran in.
    live_file: Option<String>,
    live_namespace: Option<String>,
}

/// Through live processes: the IK and safety read back from their recording.
fn replay_live(rec: &Recording, input: &Recorded, args: &ReplayArgs) -> anyhow::Result<Replay> {
    let dir = args.file.parent().unwrap_or(std::path::Path::new("."));
    let (path, ns) = crate::replay_live::play(rec, &input.config, &input.task_text, args.ik, dir)?;
    let live = Recording::open(&path)?;
    let mut replayed: Replayed = BTreeMap::new();
    for (_, r) in live.decode::<ReferenceJson>(Channel::Reference)? {
        replayed.entry(r.run_cycle).or_insert_with(|| {
            let values = [r.q_ref.as_slice(), &r.qd_ref, &r.qdd_ref].concat();
            (values, r.compute_ns)
        });
    }
    let commands = live.decode::<CommandJson>(Channel::Command)?;
    Ok(Replay {
        replayed,
        qp_replayed: qp_active(commands.iter().map(|(_, c)| c)),
        live_file: Some(path.display().to_string()),
        live_namespace: Some(ns),
    })
}

/// Offline: the setpoints through the IK, then the safety filter on the
/// replayed references, against the recorded states.
fn replay_offline(input: &Recorded, offline: &Offline<'_>, ik: IkSolver) -> anyhow::Result<Replay> {
    let (arm, config, n) = (&input.arm, &input.config, input.arm.links());
    let replayed = match ik {
        IkSolver::Polygon => offline.solve(PolygonIk::new(arm)),
        IkSolver::Pinv => offline.solve(PinvIk::new(arm)),
        IkSolver::Nn => offline.solve(ik::NnIk::new(
            arm,
            ik::Network::for_arm(n, config.ik.nn_weights.as_deref())?,
        )?),
    };
    let states_by_cycle: BTreeMap<u64, &StateJson> =
        input.states.iter().map(|s| (s.cycle, s)).collect();
    let mut filter = FilterCycle::new(config, *arm, input.scene.obstacles.clone())?;
    let mut out = vec![0.0; n];
    let mut qp_replayed: BTreeMap<i64, bool> = BTreeMap::new();
    for c in &input.commands {
        if c.flags & flags::STALE != 0 || c.run_cycle < 0 {
            continue;
        }
        let (Some(own), Some(now), Some((reference, _))) = (
            states_by_cycle.get(&c.cycle),
            states_by_cycle.get(&c.state_cycle),
            replayed.get(&c.run_cycle),
        ) else {
            continue;
        };
        let outcome = filter.command(reference, &own.q, &now.q, &now.qd, &mut out);
        let active = matches!(
            outcome,
            Outcome::Qp | Outcome::BoxActiveSet | Outcome::RowDual
        );
        qp_replayed.entry(c.run_cycle).or_insert(active);
    }
    Ok(Replay {
        replayed,
        qp_replayed,
        live_file: None,
        live_namespace: None,
    })
}

pub fn run(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    let rec = Recording::open(&args.file)?;
    let input = Recorded::load(&rec, &args.file)?;
    let (arm, n) = (input.arm, input.arm.links());
    let recorded_solver = input.references.first().map_or(u32::MAX, |r| r.solver);
    let (first_setpoint, first_reference) = input.firsts();
    let default_structure = Structure::arc(n, false)?;
    let qp_recorded = qp_active(&input.commands);
    let replay = if args.realtime {
        replay_live(&rec, &input, &args)?
    } else {
        let offline = Offline {
            first_setpoint: &first_setpoint,
            first_reference: &first_reference,
            states: &input.states,
            default_structure,
            gap_cycles: i64::from(input.config.deadline_cycles()),
            dt: input.config.period_s(),
        };
        replay_offline(&input, &offline, args.ik)?
    };
    let replayed = &replay.replayed;

    // Task cycles the recorded IK answered and the replayed one did not.
    let failed = first_reference
        .keys()
        .filter(|r| **r >= 0 && !replayed.contains_key(r))
        .count();
    let tip_err = |q: &[f64], sp: &SetpointJson| {
        let t = arm.tip(q);
        ((t.x - sp.position.x).powi(2) + (t.y - sp.position.y).powi(2)).sqrt()
    };
    let mut rows = Vec::new();
    for (&r, sp) in first_setpoint.range(0..) {
        let (Some(recorded), Some((new, ns))) = (first_reference.get(&r), replayed.get(&r)) else {
            continue;
        };
        let joint_diff = recorded
            .q_ref
            .iter()
            .zip(&new[..n])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        rows.push(Row {
            run_cycle: r,
            joint_diff,
            tip_err_recorded: tip_err(&recorded.q_ref, sp),
            tip_err_replayed: tip_err(&new[..n], sp),
            qp_recorded: qp_recorded.get(&r).copied(),
            qp_replayed: replay.qp_replayed.get(&r).copied(),
            compute_recorded_ns: recorded.compute_ns,
            compute_replayed_ns: *ns,
        });
    }
    if rows.is_empty() {
        anyhow::bail!(
            "{}: no running task cycle had both a setpoint and a reference",
            args.file.display()
        );
    }

    let out_path = args.out.clone().unwrap_or_else(|| {
        args.file
            .parent()
            .unwrap_or(std::path::Path::new("."))
            .join(format!("replay-{}.csv", args.ik.name()))
    });
    write_csv(&out_path, &rows)?;
    let compared = Compared {
        rows: &rows,
        failed,
        recorded_solver,
        out_path: &out_path,
        replay: &replay,
    };
    report(&args, &compared)?;
    Ok(ExitCode::SUCCESS)
}

/// The per-cycle comparison as CSV.
fn write_csv(out_path: &std::path::Path, rows: &[Row]) -> anyhow::Result<()> {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(out_path)
            .with_context(|| format!("creating {}", out_path.display()))?,
    );
    writeln!(f, "run_cycle,joint_ref_diff_rad,tip_error_recorded_m,tip_error_replayed_m,qp_active_recorded,qp_active_replayed,ik_compute_recorded_ns,ik_compute_replayed_ns")?;
    let b = |v: Option<bool>| v.map_or(String::new(), |v| u8::from(v).to_string());
    for r in rows {
        writeln!(
            f,
            "{},{:.6e},{:.6e},{:.6e},{},{},{},{}",
            r.run_cycle,
            r.joint_diff,
            r.tip_err_recorded,
            r.tip_err_replayed,
            b(r.qp_recorded),
            b(r.qp_replayed),
            r.compute_recorded_ns,
            r.compute_replayed_ns
        )?;
    }
    f.flush()?;
    Ok(())
}

/// The comparison of a replay with its recording.
struct Compared<'a> {
    rows: &'a [Row],
    /// Task cycles the recorded IK answered and the replayed one did not.
    failed: usize,
    recorded_solver: u32,
    out_path: &'a std::path::Path,
    replay: &'a Replay,
}

/// The replay's summary, as JSON or as text.
fn report(args: &ReplayArgs, c: &Compared<'_>) -> anyhow::Result<()> {
    let (rows, out_path) = (c.rows, c.out_path);
    let col = |f: &dyn Fn(&Row) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let diff = col(&|r| r.joint_diff);
    let (te_rec, te_new) = (col(&|r| r.tip_err_recorded), col(&|r| r.tip_err_replayed));
    let mut c_rec = col(&|r| r.compute_recorded_ns as f64);
    let mut c_new = col(&|r| r.compute_replayed_ns as f64);
    let count =
        |f: &dyn Fn(&Row) -> Option<bool>| rows.iter().filter(|r| f(r) == Some(true)).count();
    let recorded_name = match c.recorded_solver {
        0 => "polygon".to_string(),
        1 => "pinv".to_string(),
        c => format!("solver {c}"),
    };
    let summary = json!({
        "file": args.file.display().to_string(),
        "recorded_ik": recorded_name,
        "replayed_ik": args.ik.name(),
        "cycles": rows.len(),
        "unanswered_cycles": c.failed,
        "joint_ref_diff_rad": {"max": max(&diff), "rms": rms(&diff), "p50": pct(&mut diff.clone(), 0.5)},
        "tip_error_m": {
            "recorded": {"max": max(&te_rec), "rms": rms(&te_rec)},
            "replayed": {"max": max(&te_new), "rms": rms(&te_new)},
        },
        "qp_active_cycles": {"recorded": count(&|r| r.qp_recorded), "replayed": count(&|r| r.qp_replayed)},
        "ik_compute_ns": {
            "recorded": {"p50": pct(&mut c_rec, 0.5), "p99": pct(&mut c_rec, 0.99)},
            "replayed": {"p50": pct(&mut c_new, 0.5), "p99": pct(&mut c_new, 0.99)},
        },
        "csv": out_path.display().to_string(),
        "mode": if args.realtime { "realtime" } else { "offline" },
        "live_recording": c.replay.live_file,
        "live_namespace": c.replay.live_namespace,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        let s = &summary;
        println!(
            "replay ({}) of {} ({} IK recorded) through the {} IK: {} task cycles, {} without a reference",
            s["mode"].as_str().unwrap_or("?"),
            s["file"].as_str().unwrap_or("?"),
            s["recorded_ik"].as_str().unwrap_or("?"),
            s["replayed_ik"].as_str().unwrap_or("?"),
            s["cycles"],
            s["unanswered_cycles"]
        );
        println!(
            "  joint reference difference rad: max {:.3e}  rms {:.3e}  p50 {:.3e}",
            max(&diff),
            rms(&diff),
            pct(&mut diff.clone(), 0.5)
        );
        println!(
            "  reference tip error m: recorded max {:.3e} rms {:.3e}; replayed max {:.3e} rms {:.3e}",
            max(&te_rec),
            rms(&te_rec),
            max(&te_new),
            rms(&te_new)
        );
        println!(
            "  QP-active cycles: recorded {}  replayed {}",
            s["qp_active_cycles"]["recorded"], s["qp_active_cycles"]["replayed"]
        );
        println!(
            "  IK compute µs: recorded p50 {:.1} p99 {:.1}; replayed p50 {:.1} p99 {:.1}",
            s["ik_compute_ns"]["recorded"]["p50"]
                .as_f64()
                .unwrap_or(f64::NAN)
                / 1e3,
            s["ik_compute_ns"]["recorded"]["p99"]
                .as_f64()
                .unwrap_or(f64::NAN)
                / 1e3,
            s["ik_compute_ns"]["replayed"]["p50"]
                .as_f64()
                .unwrap_or(f64::NAN)
                / 1e3,
            s["ik_compute_ns"]["replayed"]["p99"]
                .as_f64()
                .unwrap_or(f64::NAN)
                / 1e3
        );
        println!("  per cycle: {}", out_path.display());
    }
    Ok(())
}
