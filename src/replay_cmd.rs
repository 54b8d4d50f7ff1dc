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

pub fn run(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    let rec = Recording::open(&args.file)?;
    let text = |name: &str| -> anyhow::Result<String> {
        String::from_utf8(rec.attachment(name)?).map_err(|e| anyhow!("{name}: {e}"))
    };
    let config = StackConfig::from_toml(&text("stack.toml")?).context("the recorded stack.toml")?;
    let task = scene::TaskSpec::parse("task.toml", &text("task.toml")?)?;
    let arm = Arm::new(config.links, config.link_length)?;
    let scene = scene::Scene::new(&task, arm)?;
    let n = arm.links();
    let states: Vec<StateJson> = rec.messages(Channel::State)?;
    let setpoints: Vec<SetpointJson> = rec.messages(Channel::Setpoint)?;
    let references: Vec<ReferenceJson> = rec.messages(Channel::Reference)?;
    let commands: Vec<CommandJson> = rec.messages(Channel::Command)?;
    if setpoints.is_empty() || states.is_empty() {
        anyhow::bail!("{}: no setpoints or states to replay", args.file.display());
    }
    let recorded_solver = references.first().map_or(u32::MAX, |r| r.solver);
    let states_by_cycle: BTreeMap<u64, &StateJson> = states.iter().map(|s| (s.cycle, s)).collect();
    // The first of every task cycle: a resent setpoint or reference repeats it.
    let mut first_setpoint: BTreeMap<i64, &SetpointJson> = BTreeMap::new();
    for s in &setpoints {
        first_setpoint.entry(s.run_cycle).or_insert(s);
    }
    let mut first_reference: BTreeMap<i64, &ReferenceJson> = BTreeMap::new();
    for r in &references {
        first_reference.entry(r.run_cycle).or_insert(r);
    }

    let default_structure = Structure::arc(n, false)?;
    let mut replayed: Replayed = BTreeMap::new();
    let mut qp_recorded: BTreeMap<i64, bool> = BTreeMap::new();
    for c in &commands {
        if c.flags & flags::STALE == 0 && c.run_cycle >= 0 {
            qp_recorded
                .entry(c.run_cycle)
                .or_insert(c.flags & flags::QP_ACTIVE != 0);
        }
    }
    let mut qp_replayed: BTreeMap<i64, bool> = BTreeMap::new();
    let mut live_file = None;
    let mut live_namespace = None;
    if args.realtime {
        let dir = args.file.parent().unwrap_or(std::path::Path::new("."));
        let (path, ns) =
            crate::replay_live::play(&rec, &config, &text("task.toml")?, args.ik, dir)?;
        live_namespace = Some(ns);
        let live = Recording::open(&path)?;
        for (_, r) in live.decode::<ReferenceJson>(Channel::Reference)? {
            replayed.entry(r.run_cycle).or_insert_with(|| {
                let values = [r.q_ref.as_slice(), &r.qd_ref, &r.qdd_ref].concat();
                (values, r.compute_ns)
            });
        }
        for (_, c) in live.decode::<CommandJson>(Channel::Command)? {
            if c.flags & flags::STALE == 0 && c.run_cycle >= 0 {
                qp_replayed
                    .entry(c.run_cycle)
                    .or_insert(c.flags & flags::QP_ACTIVE != 0);
            }
        }
        live_file = Some(path.display().to_string());
    } else {
        let offline = Offline {
            first_setpoint: &first_setpoint,
            first_reference: &first_reference,
            states: &states,
            default_structure,
            gap_cycles: i64::from(config.deadline_cycles()),
            dt: config.period_s(),
        };
        replayed = match args.ik {
            IkSolver::Polygon => offline.solve(PolygonIk::new(&arm)),
            IkSolver::Pinv => offline.solve(PinvIk::new(&arm)),
            IkSolver::Nn => offline.solve(ik::NnIk::new(
                &arm,
                ik::Network::for_arm(n, config.ik.nn_weights.as_deref())?,
            )?),
        };
        // The safety filter on the replayed references, against the recorded states.
        let mut filter = FilterCycle::new(&config, arm, scene.obstacles.clone())?;
        let mut out = vec![0.0; n];
        for c in &commands {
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
    }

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
            qp_replayed: qp_replayed.get(&r).copied(),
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
    {
        use std::io::Write;
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(&out_path)
                .with_context(|| format!("creating {}", out_path.display()))?,
        );
        writeln!(f, "run_cycle,joint_ref_diff_rad,tip_error_recorded_m,tip_error_replayed_m,qp_active_recorded,qp_active_replayed,ik_compute_recorded_ns,ik_compute_replayed_ns")?;
        let b = |v: Option<bool>| v.map_or(String::new(), |v| u8::from(v).to_string());
        for r in &rows {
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
    }
    let col = |f: &dyn Fn(&Row) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let diff = col(&|r| r.joint_diff);
    let (te_rec, te_new) = (col(&|r| r.tip_err_recorded), col(&|r| r.tip_err_replayed));
    let mut c_rec = col(&|r| r.compute_recorded_ns as f64);
    let mut c_new = col(&|r| r.compute_replayed_ns as f64);
    let count =
        |f: &dyn Fn(&Row) -> Option<bool>| rows.iter().filter(|r| f(r) == Some(true)).count();
    let recorded_name = match recorded_solver {
        0 => "polygon".to_string(),
        1 => "pinv".to_string(),
        c => format!("solver {c}"),
    };
    let summary = json!({
        "file": args.file.display().to_string(),
        "recorded_ik": recorded_name,
        "replayed_ik": args.ik.name(),
        "cycles": rows.len(),
        "unanswered_cycles": failed,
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
        "live_recording": live_file,
        "live_namespace": live_namespace,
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
    Ok(ExitCode::SUCCESS)
}
