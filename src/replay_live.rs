//! `polyarm replay --realtime`: the recording played back through live
//! processes. A player takes arm_sim's and the planner's places (its node is
//! named `arm_sim`, the clock the others watch) and publishes the recorded
//! states and setpoints at their recorded times; the chosen IK and safety run
//! as real processes, and a recorder writes what they answer.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use bus::messages::{Stamps, StateHeader};
use bus::ports::{SetpointOutlet, SliceOutlet};
use bus::time::now_ns;
use config::IkSolver;
use config::StackConfig;
use record::channels::{Channel, SetpointJson, StateJson};
use record::Recording;

/// How long the IK and safety may take to come up.
const STARTUP: Duration = Duration::from_secs(10);
/// After the last state, how long the processes may take to exit.
const DRAIN: Duration = Duration::from_secs(10);

enum Event<'a> {
    State(&'a StateJson),
    Setpoint(&'a SetpointJson),
}

fn spawn(
    exe: &Path,
    dir: &Path,
    role: config::Role,
    config: &Path,
    task: Option<&Path>,
) -> anyhow::Result<Child> {
    let log = std::fs::File::create(dir.join(format!("{role}.log")))?;
    let mut cmd = Command::new(exe);
    cmd.arg("node").arg(role.name()).arg("--config").arg(config);
    if let Some(t) = task {
        cmd.arg("--task").arg(t);
    }
    cmd.arg("--report").arg(dir.join(format!("{role}.json")));
    cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(log);
    cmd.spawn().with_context(|| format!("starting {role}"))
}

fn wait_or_kill(child: &mut Child, limit: Duration) {
    let since = Instant::now();
    while since.elapsed() < limit {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// The recorded states and setpoints in time order, from the first state on.
fn events<'a>(
    states: &'a [StateJson],
    setpoints: &'a [SetpointJson],
) -> anyhow::Result<Vec<(u64, Event<'a>)>> {
    let first = states.first().context("no states to play")?.stamps.state_ns;
    let mut events: Vec<(u64, Event)> = states
        .iter()
        .map(|s| (s.stamps.state_ns, Event::State(s)))
        .chain(
            setpoints
                .iter()
                .map(|s| (s.stamps.planner_ns, Event::Setpoint(s))),
        )
        .filter(|(t, _)| *t >= first)
        .collect();
    events.sort_by_key(|(t, _)| *t);
    Ok(events)
}

/// The live replay's folder, `replay-<ik>-live`, and what it holds.
struct LiveRun {
    dir: PathBuf,
    config: StackConfig,
    config_path: PathBuf,
    task_path: PathBuf,
}

impl LiveRun {
    /// Writes the recorded stack (in namespace `name`, with `ik`) and task into the folder.
    fn create(
        config: &StackConfig,
        task_toml: &str,
        ik: IkSolver,
        name: &str,
        dir: &Path,
    ) -> anyhow::Result<Self> {
        let mut config = config.clone();
        config.namespace = name.to_string();
        config.ik.solver = ik;
        let run = dir.join(format!("replay-{}-live", ik.name()));
        std::fs::create_dir_all(&run).with_context(|| format!("creating {}", run.display()))?;
        let config_path = run.join("stack.toml");
        std::fs::write(&config_path, config.to_toml())?;
        let task_path = run.join("task.toml");
        std::fs::write(&task_path, task_toml)?;
        Ok(Self {
            dir: run,
            config,
            config_path,
            task_path,
        })
    }
}

/// Plays `rec` through a live `ik` and safety in a namespace of its own;
/// returns the new recording and the namespace.
///
/// # Errors
/// Processes that do not start, or a bus failure.
pub fn play(
    rec: &Recording,
    config: &StackConfig,
    task_toml: &str,
    ik: IkSolver,
    dir: &Path,
) -> anyhow::Result<(PathBuf, String)> {
    let states: Vec<StateJson> = rec.messages(Channel::State)?;
    let setpoints: Vec<SetpointJson> = rec.messages(Channel::Setpoint)?;
    let events = events(&states, &setpoints)?;

    let name = format!("replay{}", std::process::id());
    let live = LiveRun::create(config, task_toml, ik, &name, dir)?;
    let (run, config, config_path, task_path) =
        (&live.dir, &live.config, &live.config_path, &live.task_path);
    let ns = bus::Namespace::of(config);
    let hash = config.stack_hash();
    let exe = std::env::current_exe()?;
    let out = run.join("run.mcap");
    let _ = ns.clean();

    // The player's ports first, so that the processes find the services.
    let node = ns.create_node(config::Role::ArmSim.name())?;
    let state_out = bus::open::state_outlet(&node, &ns, config.links)?;
    let setpoint_out = bus::open::setpoint_outlet(&node, &ns)?;
    let mut recorder = launch::recorder::start_recorder(
        &exe,
        run,
        config_path,
        task_path,
        &[config_path.clone(), task_path.clone()],
        &out,
    )?;
    let mut safety = spawn(
        &exe,
        run,
        config::Role::Safety,
        config_path,
        Some(task_path),
    )?;
    let mut ik_child = spawn(&exe, run, config::Role::Ik, config_path, None)?;
    let task_hash = scene::TaskSpec::parse("task.toml", task_toml)?.hash();
    let player = Player {
        state_out: &state_out,
        setpoint_out: &setpoint_out,
        hash,
        task_hash,
        links: config.links,
    };
    let result = await_processes(&ns, run).and_then(|()| player.play(&events));
    wait_or_kill(&mut safety, DRAIN);
    wait_or_kill(&mut ik_child, DRAIN);
    drop(state_out);
    drop(setpoint_out);
    drop(node);
    launch::recorder::await_observer(&mut recorder);
    let _ = ns.clean();
    result?;
    Ok((out, name))
}

/// Waits until the IK and safety are up in `ns`, and their ports with them.
fn await_processes(ns: &bus::Namespace, run: &Path) -> anyhow::Result<()> {
    let since = Instant::now();
    while ns.find_node(config::Role::Ik.name()) != Some(true)
        || ns.find_node(config::Role::Safety.name()) != Some(true)
    {
        if since.elapsed() > STARTUP {
            bail!(
                "the ik and safety did not come up within {} s (see {})",
                STARTUP.as_secs(),
                run.display()
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    // Their ports come right after their nodes.
    std::thread::sleep(Duration::from_millis(300));
    Ok(())
}

/// The player's side of the live replay: arm_sim's state and the planner's
/// setpoint ports, and the hashes the processes check.
struct Player<'a> {
    state_out: &'a SliceOutlet<StateHeader>,
    setpoint_out: &'a SetpointOutlet,
    hash: u64,
    task_hash: u64,
    links: usize,
}

impl Player<'_> {
    /// Publishes every event at its recorded time, shifted to start now.
    fn play(&self, events: &[(u64, Event<'_>)]) -> anyhow::Result<()> {
        let (start_rec, start_now) = (events[0].0, now_ns());
        let offset = start_now as i128 - start_rec as i128;
        let shift = |t: u64| {
            if t == 0 {
                0
            } else {
                (t as i128 + offset).max(0) as u64
            }
        };
        for (t, e) in events {
            let due = shift(*t);
            loop {
                let now = now_ns();
                if now >= due {
                    break;
                }
                let left = due - now;
                if left > 200_000 {
                    std::thread::sleep(Duration::from_nanos(left - 100_000));
                } else {
                    std::hint::spin_loop();
                }
            }
            self.send(e, &shift)?;
        }
        Ok(())
    }

    /// Sends one recorded message, its times shifted by `shift`.
    fn send(&self, e: &Event<'_>, shift: &dyn Fn(u64) -> u64) -> anyhow::Result<()> {
        let n = self.links;
        match e {
            Event::State(s) => {
                let header = StateHeader {
                    cycle: s.cycle,
                    run_cycle: s.run_cycle,
                    phase: s.phase,
                    links: s.links,
                    cycles_since_disturbance: s.cycles_since_disturbance,
                    flags: s.flags,
                    config_hash: self.hash,
                    task_hash: self.task_hash,
                    next_tick_ns: shift(s.next_tick_ns),
                    stamps: Stamps {
                        state_ns: now_ns(),
                        ..Stamps::default()
                    },
                };
                self.state_out.send(2 * n, |p| {
                    p[..n].copy_from_slice(&s.q);
                    p[n..].copy_from_slice(&s.qd);
                    header
                })?;
            }
            Event::Setpoint(sp) => {
                let mut m = sp.to_msg();
                m.config_hash = self.hash;
                m.stamps.state_ns = shift(m.stamps.state_ns);
                m.stamps.planner_ns = now_ns();
                self.setpoint_out.send(m)?;
            }
        }
        Ok(())
    }
}
