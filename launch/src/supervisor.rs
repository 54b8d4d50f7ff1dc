//! Children of `polyarm run`: how a node role is started, how the
//! [`Supervisor`] watches them (restarting a dead stage under `--respawn`,
//! stopping the stack in order when the run fails, is interrupted or runs
//! too long), and how an exit is described.

use config::Role;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use planner::ProfileName;
use serde_json::Value;

use crate::footprint::{Footprint, Sampler};
use crate::split_args::link_exe;
use crate::stop::{LinkStop, OrderedStop};

/// Respawns of one role under `--respawn`.
pub const MAX_RESPAWNS: u32 = 3;

pub fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with status {c}"),
        (None, Some(s)) => {
            let name = match s {
                libc::SIGKILL => " (SIGKILL)",
                libc::SIGTERM => " (SIGTERM)",
                libc::SIGSEGV => " (SIGSEGV)",
                libc::SIGBUS => " (SIGBUS)",
                libc::SIGABRT => " (SIGABRT)",
                libc::SIGINT => " (SIGINT)",
                _ => "",
            };
            format!("was killed by signal {s}{name}")
        }
        _ => "ended".into(),
    }
}

/// How the launcher starts (and restarts) one node role.
pub struct Spawner {
    pub exe: PathBuf,
    pub run_dir: PathBuf,
    pub config_path: PathBuf,
    pub task_path: PathBuf,
    pub launch_ns: u64,
    pub profile: Option<ProfileName>,
    pub duration: Option<f64>,
    pub floor: bool,
}

impl Spawner {
    /// Starts `role` in process group `pgid` (0: a new one). A respawn (`attempt`
    /// > 0) logs to `<role>.<attempt>.log` and reports to `<role>.json` as before.
    pub fn spawn(&self, role: &str, pgid: i32, attempt: u32) -> anyhow::Result<Child> {
        let dir = &self.run_dir;
        let mut cmd = Command::new(&self.exe);
        cmd.arg("node")
            .arg(role)
            .arg("--config")
            .arg(&self.config_path);
        cmd.arg("--report").arg(dir.join(format!("{role}.json")));
        if self.floor {
            cmd.arg("--floor");
        }
        match Role::from_name(role) {
            Some(Role::ArmSim) => {
                cmd.arg("--task")
                    .arg(&self.task_path)
                    .arg("--hgrm-dir")
                    .arg(dir)
                    .arg("--launch-ns")
                    .arg(self.launch_ns.to_string());
            }
            Some(Role::Safety) => {
                cmd.arg("--task").arg(&self.task_path);
            }
            Some(Role::Planner) => {
                cmd.arg("--task").arg(&self.task_path);
                if let Some(p) = self.profile {
                    cmd.arg("--profile").arg(format!("{p:?}").to_lowercase());
                }
                if let Some(d) = self.duration {
                    cmd.arg("--duration").arg(d.to_string());
                }
            }
            _ => {}
        }
        let log_name = if attempt == 0 {
            format!("{role}.log")
        } else {
            format!("{role}.{attempt}.log")
        };
        self.start(cmd, &log_name, pgid, role)
    }

    /// Starts `cmd` in process group `pgid`, its stderr to `log_name` in the run folder.
    fn start(
        &self,
        mut cmd: Command,
        log_name: &str,
        pgid: i32,
        what: &str,
    ) -> anyhow::Result<Child> {
        let log = std::fs::File::create(self.run_dir.join(log_name))?;
        cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(log);
        {
            use std::os::unix::process::CommandExt;
            cmd.process_group(pgid);
        }
        cmd.spawn().with_context(|| format!("starting {what}"))
    }
}

impl Spawner {
    /// Starts `polyarm-link` for this half, with the half's stack.toml.
    pub fn spawn_link(&self, link_exe: &Path, pgid: i32) -> anyhow::Result<Child> {
        let mut cmd = Command::new(link_exe);
        cmd.arg("--config")
            .arg(&self.config_path)
            .arg("--report")
            .arg(self.run_dir.join("link.json"));
        self.start(cmd, "link.log", pgid, "polyarm-link")
    }
}

pub fn write_pids(run_dir: &Path, children: &[(&str, Child)]) -> anyhow::Result<()> {
    let pids: std::collections::BTreeMap<String, u32> = children
        .iter()
        .map(|(r, c)| (r.to_string(), c.id()))
        .collect();
    let tmp = run_dir.join("pids.json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&pids)?)?;
    std::fs::rename(&tmp, run_dir.join("pids.json"))?;
    Ok(())
}

pub fn last_error_line(log: &Path) -> Option<String> {
    let text = std::fs::read_to_string(log).ok()?;
    text.lines()
        .rev()
        .find(|l| l.starts_with("error:"))
        .map(str::to_string)
}

/// Which dead process is started again: under `--respawn`, a planner, IK or
/// safety, up to [`MAX_RESPAWNS`] times each, while the clock runs. A dead
/// arm_sim or link is never restarted: it ends the run.
pub struct RespawnPolicy {
    enabled: bool,
    counts: BTreeMap<&'static str, u32>,
}

impl RespawnPolicy {
    pub fn new(enabled: bool) -> Self {
        Self {
            enabled,
            counts: BTreeMap::new(),
        }
    }

    /// The attempt number (counted) if `role`, just died, is to be started
    /// again; `None` if its death fails the run.
    fn next_attempt(&mut self, role: &'static str, clock_alive: bool) -> Option<u32> {
        let count = self.counts.entry(role).or_insert(0);
        let respawn = self.enabled
            && role != Role::ArmSim.name()
            && role != bus::split::LINK_ROLE
            && *count < MAX_RESPAWNS
            && clock_alive;
        respawn.then(|| {
            *count += 1;
            *count
        })
    }
}

/// How the supervisor bounds and watches a run.
pub struct Rules {
    /// Wall time after which the run is stopped.
    pub limit: Duration,
    /// How long arm_sim may take to brake the arm to rest, s.
    pub rest_bound_s: f64,
    /// Seconds between endurance samples.
    pub sample_every: f64,
    /// With `--ik external`: seconds to wait for it to connect.
    pub external_ik_timeout: Option<f64>,
    /// The stack's namespace.
    pub namespace: bus::Namespace,
    pub quiet: bool,
}

/// What the supervisor saw of a run once every child is gone.
pub struct Supervised {
    /// How each role's last process ended.
    pub exits: Value,
    /// Why the run was stopped (the first reason), if it was.
    pub failure: Option<String>,
    /// Processes that died during the run, and whether each was respawned.
    pub faults: Vec<Value>,
    pub footprint: Footprint,
}

/// The processes of a run while it runs: a dying planner, IK or safety is
/// respawned (its [`RespawnPolicy`]) or the run is stopped in order: arm_sim
/// first, which brakes the arm to rest within its limits and exits, then the
/// others. A dead arm_sim ends the run; the others notice its node is gone
/// and exit on their own.
pub struct Supervisor {
    spawner: Spawner,
    children: Vec<(&'static str, Child)>,
    /// Each child's exit, once it exited.
    statuses: Vec<Option<ExitStatus>>,
    /// Each child's role and PID, for the footprint.
    pids: Vec<(&'static str, u32)>,
    /// The process group of every child.
    pgid: i32,
    /// The index of arm_sim among the children (none on a half without it).
    clock: Option<usize>,
    respawn: RespawnPolicy,
    link_stop: Option<LinkStop>,
    stop: Option<OrderedStop>,
    failure: Option<String>,
    faults: Vec<Value>,
    /// When the launch began.
    started: Instant,
}

impl Supervisor {
    /// Starts `roles` in order in one new process group, and on a split stack
    /// (`linked`) the link after them, which relays between the services
    /// they opened; writes `pids.json`.
    ///
    /// # Errors
    /// A process cannot be started, or the PID file cannot be written.
    pub fn start(
        spawner: Spawner,
        roles: &[&'static str],
        linked: bool,
        started: Instant,
        respawn: RespawnPolicy,
    ) -> anyhow::Result<Self> {
        let mut children: Vec<(&'static str, Child)> = Vec::new();
        let mut pgid: i32 = 0;
        for role in roles {
            let child = spawner.spawn(role, pgid, 0)?;
            if pgid == 0 {
                pgid = child.id() as i32;
            }
            children.push((role, child));
        }
        if linked {
            let child = spawner.spawn_link(&link_exe()?, pgid)?;
            if pgid == 0 {
                pgid = child.id() as i32;
            }
            children.push((bus::split::LINK_ROLE, child));
        }
        let clock = children.iter().position(|(r, _)| *r == Role::ArmSim.name());
        let link_stop = LinkStop::new(&children);
        write_pids(&spawner.run_dir, &children)?;
        Ok(Self {
            statuses: vec![None; children.len()],
            pids: children.iter().map(|(r, c)| (*r, c.id())).collect(),
            spawner,
            children,
            pgid,
            clock,
            respawn,
            link_stop,
            stop: None,
            failure: None,
            faults: Vec::new(),
            started,
        })
    }

    /// The roles started, the link included.
    pub fn roles(&self) -> Vec<String> {
        self.children.iter().map(|(r, _)| r.to_string()).collect()
    }

    /// Watches the children until every one is gone.
    ///
    /// # Errors
    /// The PID file cannot be rewritten after a respawn.
    pub fn supervise(mut self, rules: &Rules) -> anyhow::Result<Supervised> {
        let mut sampler = Sampler::new(self.started, rules.sample_every);
        // With --ik external: until a node `ik` shows up in the namespace.
        let mut awaiting_ik = rules
            .external_ik_timeout
            .map(|t| self.started + Duration::from_secs_f64(t));
        if let (Some(timeout), false) = (rules.external_ik_timeout, rules.quiet) {
            eprintln!(
                "polyarm: waiting up to {timeout:.0} s for an external IK (a node named 'ik' in namespace '{}'), e.g. the Python one (examples/python-ik/README.md):\n  target/python-ik-venv/bin/python examples/python-ik/ik.py --namespace {}",
                rules.namespace.name(), rules.namespace.name()
            );
        }
        loop {
            if let Some(deadline) = awaiting_ik {
                if self.external_ik_connected(deadline, rules) {
                    awaiting_ik = None;
                }
            }
            let all_running = self.statuses.iter().all(Option::is_none);
            sampler.tick(&self.pids, &rules.namespace, all_running);
            self.reap()?;
            if self.statuses.iter().all(Option::is_some) {
                break;
            }
            if let Some(l) = &mut self.link_stop {
                l.advance(&self.children, &self.statuses);
            }
            self.stop_when_due(rules);
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(self.finish(sampler.footprint))
    }

    /// True once the external IK's node is in the namespace; past `deadline`
    /// without it, the run fails.
    fn external_ik_connected(&mut self, deadline: Instant, rules: &Rules) -> bool {
        if rules.namespace.find_node(config::Role::Ik.name()) == Some(true) {
            if !rules.quiet {
                eprintln!("polyarm: external IK connected");
            }
            return true;
        }
        if Instant::now() > deadline && self.failure.is_none() {
            self.failure = Some(format!(
                "no external IK connected within {:.0} s (no node 'ik' in namespace '{}')",
                rules.external_ik_timeout.unwrap_or_default(),
                rules.namespace.name()
            ));
        }
        false
    }

    /// Collects the children that exited; a failed one is respawned or fails the run.
    fn reap(&mut self) -> anyhow::Result<()> {
        for i in 0..self.children.len() {
            if self.statuses[i].is_some() {
                continue;
            }
            let role = self.children[i].0;
            let Ok(Some(status)) = self.children[i].1.try_wait() else {
                continue;
            };
            self.statuses[i] = Some(status);
            let stopping = self.stop.is_some();
            if status.success() || stopping {
                continue;
            }
            self.on_failed_exit(i, role, status)?;
        }
        Ok(())
    }

    /// Child `i` (`role`) failed: a fault, and a respawn or the run's failure.
    fn on_failed_exit(
        &mut self,
        i: usize,
        role: &'static str,
        status: ExitStatus,
    ) -> anyhow::Result<()> {
        let why = last_error_line(&self.spawner.run_dir.join(format!("{role}.log")))
            .map(|l| format!(": {l}"))
            .unwrap_or_default();
        let at_s = self.started.elapsed().as_secs_f64();
        // On a half without the clock, the clock is the other half's.
        let clock_alive = self.clock.is_none_or(|c| self.statuses[c].is_none());
        let attempt = self.respawn.next_attempt(role, clock_alive);
        self.faults.push(serde_json::json!({
            "process": role,
            "status": describe(status),
            "at_s": at_s,
            "at_ns": bus::time::now_ns(),
            "respawned": attempt.is_some(),
        }));
        let Some(attempt) = attempt else {
            self.failure
                .get_or_insert(format!("{role} {}{why}", describe(status)));
            return Ok(());
        };
        eprintln!(
            "polyarm: {role} {}{why}: respawning ({attempt} of {MAX_RESPAWNS})",
            describe(status),
        );
        match self.spawner.spawn(role, self.pgid, attempt) {
            Ok(child) => {
                self.pids[i] = (role, child.id());
                self.children[i].1 = child;
                self.statuses[i] = None;
                write_pids(&self.spawner.run_dir, &self.children)?;
            }
            Err(e) => {
                self.failure
                    .get_or_insert(format!("{role} could not be respawned: {e:#}"));
            }
        }
        Ok(())
    }

    /// Begins the ordered stop once the run failed, was interrupted or ran
    /// past its limit, and moves it on.
    fn stop_when_due(&mut self, rules: &Rules) {
        let interrupted = crate::interrupt::interrupted();
        let overdue = self.started.elapsed() > rules.limit;
        if self.stop.is_none() && (self.failure.is_some() || interrupted || overdue) {
            if self.failure.is_none() {
                self.failure = Some(if interrupted {
                    "interrupted".to_string()
                } else {
                    format!(
                        "run did not finish within {:.0} s",
                        rules.limit.as_secs_f64()
                    )
                });
            }
            self.stop = Some(OrderedStop::begin(
                &self.children,
                &self.statuses,
                self.clock,
                rules.rest_bound_s,
            ));
        }
        if let Some(s) = &mut self.stop {
            s.advance(&self.children, &self.statuses, self.clock, self.pgid);
        }
    }

    fn finish(self, footprint: Footprint) -> Supervised {
        let exits: serde_json::Map<String, Value> = self
            .children
            .iter()
            .zip(&self.statuses)
            .map(|((role, _), st)| {
                (
                    role.to_string(),
                    Value::String(st.map_or("running".into(), describe)),
                )
            })
            .collect();
        Supervised {
            exits: Value::Object(exits),
            failure: self.failure,
            faults: self.faults,
            footprint,
        }
    }
}
