//! Children of `polyarm run`: how a node role is started (and restarted under
//! `--respawn`), how a stack is stopped in order, and how an exit is described.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use planner::ProfileName;

pub fn describe(status: std::process::ExitStatus) -> String {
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
        match role {
            "arm_sim" => {
                cmd.arg("--task")
                    .arg(&self.task_path)
                    .arg("--hgrm-dir")
                    .arg(dir)
                    .arg("--launch-ns")
                    .arg(self.launch_ns.to_string());
            }
            "safety" => {
                cmd.arg("--task").arg(&self.task_path);
            }
            "planner" => {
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

/// Stopping a stack in order: arm_sim first (SIGTERM is its controlled stop:
/// it brakes the arm to rest within the limits, then exits), then safety, the
/// IK and the planner; the link to another half is [`LinkStop`]'s. On a half
/// without arm_sim the stages are signalled at once. Whoever outlasts its
/// grace is killed.
pub struct OrderedStop {
    since: Instant,
    /// arm_sim may take the braking bound plus this long before it is killed.
    clock_grace: Duration,
    others_signalled: Option<Instant>,
}

impl OrderedStop {
    pub fn begin(
        children: &[(&str, Child)],
        statuses: &[Option<std::process::ExitStatus>],
        clock: Option<usize>,
        rest_bound_s: f64,
    ) -> Self {
        if let Some(c) = clock.filter(|c| statuses[*c].is_none()) {
            signal(&children[c].1, libc::SIGTERM);
        }
        Self {
            since: Instant::now(),
            clock_grace: Duration::from_secs_f64(rest_bound_s + 3.0),
            others_signalled: None,
        }
    }

    pub fn advance(
        &mut self,
        children: &[(&str, Child)],
        statuses: &[Option<std::process::ExitStatus>],
        clock: Option<usize>,
        pgid: i32,
    ) {
        let clock_gone = clock.is_none_or(|c| statuses[c].is_some());
        if let Some(c) = clock.filter(|_| !clock_gone) {
            if self.since.elapsed() > self.clock_grace {
                signal(&children[c].1, libc::SIGKILL);
            }
        }
        let is_link = |role: &str| role == bus::half::LINK_ROLE;
        if clock_gone && self.others_signalled.is_none() {
            for (i, (role, child)) in children.iter().enumerate() {
                if Some(i) != clock && !is_link(role) && statuses[i].is_none() {
                    signal(child, libc::SIGTERM);
                }
            }
            self.others_signalled = Some(Instant::now());
        }
        if self
            .others_signalled
            .is_some_and(|t| t.elapsed() > Duration::from_secs(5))
        {
            // SAFETY: signals only the process group this launcher created.
            unsafe { libc::kill(-pgid, libc::SIGKILL) };
        }
    }
}

/// The link to the other half stops after this half's stages, whatever ended
/// them: SIGTERM 0.5 s after the last stage is gone, so that what is still in
/// flight (the state that says DONE, the last reference) crosses; SIGKILL
/// 5 s after the stages.
pub struct LinkStop {
    index: usize,
    stages_gone_at: Option<Instant>,
    signalled: [bool; 2],
}

impl LinkStop {
    /// `None` when no child is the link (a whole stack on one host).
    pub fn new(children: &[(&str, Child)]) -> Option<Self> {
        let index = children
            .iter()
            .position(|(r, _)| *r == bus::half::LINK_ROLE)?;
        Some(Self {
            index,
            stages_gone_at: None,
            signalled: [false; 2],
        })
    }

    pub fn advance(
        &mut self,
        children: &[(&str, Child)],
        statuses: &[Option<std::process::ExitStatus>],
    ) {
        let stages_gone = (0..statuses.len()).all(|i| i == self.index || statuses[i].is_some());
        if !stages_gone || statuses[self.index].is_some() {
            return;
        }
        let since = self
            .stages_gone_at
            .get_or_insert_with(Instant::now)
            .elapsed();
        for (k, (after, sig)) in [(0.5, libc::SIGTERM), (5.0, libc::SIGKILL)]
            .into_iter()
            .enumerate()
        {
            if !self.signalled[k] && since > Duration::from_secs_f64(after) {
                self.signalled[k] = true;
                signal(&children[self.index].1, sig);
            }
        }
    }
}

/// Sends `sig` to one child by its PID.
fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: the PID is this launcher's own child, not yet reaped.
    unsafe { libc::kill(child.id() as i32, sig) };
}

pub fn last_error_line(log: &Path) -> Option<String> {
    let text = std::fs::read_to_string(log).ok()?;
    text.lines()
        .rev()
        .find(|l| l.starts_with("error:"))
        .map(str::to_string)
}
