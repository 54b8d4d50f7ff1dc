//! Footprint of a running stack: peak RSS of each child from /proc, and the bytes
//! its namespace holds in /dev/shm and /tmp/iceoryx2 (found by its file prefix).

use std::collections::BTreeMap;
use std::os::unix::fs::MetadataExt;
use std::path::Path;
use std::time::{Duration, Instant};

use serde::Serialize;

/// Largest values seen over the samples of a run.
#[derive(Debug, Default, Clone, Serialize)]
pub struct Footprint {
    /// Peak resident set (VmHWM) per process, KiB.
    pub peak_rss_kib: BTreeMap<String, u64>,
    /// Sizes of the namespace's files in /dev/shm: apparent and allocated, bytes.
    pub shm_bytes: u64,
    pub shm_allocated_bytes: u64,
    /// Sizes of the namespace's files under /tmp/iceoryx2, bytes.
    pub tmp_bytes: u64,
    /// Files of the namespace in /dev/shm, at the largest sample.
    pub shm_files: usize,
    /// Endurance: resident set (VmRSS) per process at each periodic sample, KiB;
    /// the first is taken one sample period after launch, once the loop runs.
    pub rss_samples_kib: BTreeMap<String, Vec<u64>>,
    /// Seconds since launch of those samples.
    pub sample_times_s: Vec<f64>,
    /// Largest VmRSS above the first sample, per process, KiB.
    pub rss_growth_kib: BTreeMap<String, u64>,
    /// Files of the namespace that appeared in /dev/shm after the first sample.
    pub shm_files_added: Vec<String>,
    /// CPU time (user + system) per process at its last sample, s.
    pub cpu_s: BTreeMap<String, f64>,
    #[serde(skip)]
    baseline: Option<std::collections::BTreeSet<String>>,
}

/// utime + stime of `pid`, s (fields 14 and 15 of /proc/<pid>/stat).
fn cpu_seconds(pid: u32) -> Option<f64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name may hold spaces; the fields after it are fixed.
    let rest = &text[text.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    // SAFETY: sysconf only reads a constant.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (hz > 0).then(|| ticks as f64 / hz as f64)
}

/// How much a process's VmRSS may grow past its first periodic sample, KiB.
/// Shared-memory pages count in VmRSS once touched, and a ring's samples are
/// first touched as it wraps: up to the namespace's whole segment bound
/// (2.4 MiB at n = 6). Add 1 MiB of allocator and page-cache slack.
pub fn rss_growth_bound_kib(links: usize, namespace: &bus::Namespace) -> u64 {
    bus::shm_bound_bytes(links, namespace) / 1024 + 1024
}

fn vm_rss_kib(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = text.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn shm_names(prefix: &str) -> std::collections::BTreeSet<String> {
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

fn vm_hwm_kib(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = text.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn files_with_prefix(dir: &Path, prefix: &str, recurse: bool, total: &mut (u64, u64, usize)) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let Ok(meta) = e.metadata() else { continue };
        if meta.is_dir() {
            if recurse {
                files_with_prefix(&e.path(), prefix, true, total);
            }
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            total.0 += meta.len();
            total.1 += meta.blocks() * 512;
            total.2 += 1;
        }
    }
}

/// Files of `namespace` in /dev/shm and under /tmp/iceoryx2 (what a stack left behind).
pub fn namespace_files(namespace: &bus::Namespace) -> usize {
    let prefix = namespace.file_prefix();
    let mut shm = (0, 0, 0);
    files_with_prefix(Path::new("/dev/shm"), &prefix, false, &mut shm);
    let mut tmp = (0, 0, 0);
    files_with_prefix(Path::new("/tmp/iceoryx2"), &prefix, true, &mut tmp);
    shm.2 + tmp.2
}

impl Footprint {
    /// Takes one sample of `children` (role, pid) and of the namespace's files.
    pub fn sample(&mut self, children: &[(&str, u32)], namespace: &bus::Namespace) {
        for (role, pid) in children {
            if let Some(kib) = vm_hwm_kib(*pid) {
                let slot = self.peak_rss_kib.entry(role.to_string()).or_default();
                *slot = (*slot).max(kib);
            }
            if let Some(cpu) = cpu_seconds(*pid) {
                self.cpu_s.insert(role.to_string(), cpu);
            }
        }
        let prefix = namespace.file_prefix();
        let mut shm = (0, 0, 0);
        files_with_prefix(Path::new("/dev/shm"), &prefix, false, &mut shm);
        let mut tmp = (0, 0, 0);
        files_with_prefix(Path::new("/tmp/iceoryx2"), &prefix, true, &mut tmp);
        if shm.0 >= self.shm_bytes {
            self.shm_bytes = shm.0;
            self.shm_files = shm.2;
        }
        self.shm_allocated_bytes = self.shm_allocated_bytes.max(shm.1);
        self.tmp_bytes = self.tmp_bytes.max(tmp.0);
    }

    /// One endurance sample: every child's VmRSS and the namespace's file names.
    pub fn sample_endurance(
        &mut self,
        children: &[(&str, u32)],
        namespace: &bus::Namespace,
        since_launch_s: f64,
    ) {
        self.sample_times_s.push(since_launch_s);
        for (role, pid) in children {
            let Some(kib) = vm_rss_kib(*pid) else {
                continue;
            };
            let samples = self.rss_samples_kib.entry(role.to_string()).or_default();
            samples.push(kib);
            let growth = kib.saturating_sub(samples[0]);
            let slot = self.rss_growth_kib.entry(role.to_string()).or_default();
            *slot = (*slot).max(growth);
        }
        let names = shm_names(&namespace.file_prefix());
        match &self.baseline {
            None => self.baseline = Some(names),
            Some(base) => {
                for n in names.difference(base) {
                    if !self.shm_files_added.contains(n) {
                        self.shm_files_added.push(n.clone());
                    }
                }
            }
        }
    }
}

/// When the supervisor samples the footprint of a running stack: peak RSS
/// and the namespace's files every 100 ms, and an endurance sample every
/// `--sample-every` seconds while every child runs.
pub struct Sampler {
    pub footprint: Footprint,
    started: Instant,
    last_sample: Instant,
    every: Duration,
    next_endurance: Instant,
}

impl Sampler {
    /// A sampler for a stack launched at `started`.
    pub fn new(started: Instant, sample_every_s: f64) -> Self {
        let every = Duration::from_secs_f64(sample_every_s.max(0.1));
        Self {
            footprint: Footprint::default(),
            started,
            last_sample: Instant::now(),
            every,
            next_endurance: started + every,
        }
    }

    /// Takes the samples that are due of `children` (role, pid).
    pub fn tick(
        &mut self,
        children: &[(&str, u32)],
        namespace: &bus::Namespace,
        all_running: bool,
    ) {
        if Instant::now() >= self.next_endurance && all_running {
            self.footprint.sample_endurance(
                children,
                namespace,
                self.started.elapsed().as_secs_f64(),
            );
            self.next_endurance += self.every;
        }
        if self.last_sample.elapsed() >= Duration::from_millis(100) {
            self.footprint.sample(children, namespace);
            self.last_sample = Instant::now();
        }
    }
}

/// Free bytes of the file system holding `path` (for /dev/shm: what segments can still take).
pub fn free_bytes(path: &str) -> Option<u64> {
    let c = std::ffi::CString::new(path).ok()?;
    // SAFETY: statvfs writes only into the zeroed struct we pass.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    (rc == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

/// Refuses a stack whose shared memory would not fit, before any process starts:
/// iceoryx2 sizes its segments up front, and a segment that does not fit in
/// /dev/shm fails as a SIGBUS on first touch, not as an error.
///
/// # Errors
/// Names the bytes needed and the bytes available.
pub fn check_shm_fits(config: &config::StackConfig) -> anyhow::Result<u64> {
    let need = bus::shm_bound_bytes(config.links, &bus::Namespace::of(config));
    let free = free_bytes("/dev/shm");
    let limit = config.shm_limit_mib.map(|m| (m * 1048576.0) as u64);
    let (avail, what) = match (free, limit) {
        (Some(f), Some(l)) if l < f => (
            l,
            format!("shm_limit_mib = {}", config.shm_limit_mib.unwrap_or(0.0)),
        ),
        (Some(f), _) => (f, "free in /dev/shm".to_string()),
        (None, Some(l)) => (
            l,
            format!("shm_limit_mib = {}", config.shm_limit_mib.unwrap_or(0.0)),
        ),
        (None, None) => return Ok(need),
    };
    if need > avail {
        anyhow::bail!(
            "the stack needs up to {:.1} MiB of shared memory at {} links, but only {:.1} MiB is available ({what}): give /dev/shm more room (docker run --shm-size=…) or use fewer links",
            need as f64 / 1048576.0,
            config.links,
            avail as f64 / 1048576.0
        );
    }
    Ok(need)
}
