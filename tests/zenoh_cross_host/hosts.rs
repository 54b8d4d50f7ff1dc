//! Two hosts on one machine for the cross-host test, made one of two ways:
//!
//! - **Namespaces** (root, `ip` and `unshare`): two network namespaces joined
//!   by a veth pair with addresses the test picks, and each half in a mount
//!   namespace with a fresh tmpfs on /dev/shm and /tmp/iceoryx2. The halves
//!   share no file and no network but the veth.
//! - **Domains** (anything else): the halves run in this machine's network
//!   namespace as two iceoryx2 domains (`--domain`, `link.domain`: different file
//!   prefixes, so they share no file), over loopback through a forwarder of
//!   the test's own, which can hold the link.
//!
//! `POLYARM_CROSS_HOST=netns|domains` forces one; otherwise namespaces when
//! they can be made, and the test says which it used.

use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::common::netns::find_tool;
use crate::common::{assert_no_leftovers, POLYARM};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Namespaces,
    Domains,
}

fn tool(name: &str) -> PathBuf {
    find_tool(name).unwrap_or_else(|| panic!("{name} is not installed"))
}

fn run(cmd: &Path, args: &[&str]) -> Result<(), String> {
    let out = Command::new(cmd)
        .args(args)
        .output()
        .map_err(|e| format!("{}: {e}", cmd.display()))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{} {args:?}: {}",
            cmd.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

fn sh(cmd: &Path, args: &[&str]) {
    if let Err(e) = run(cmd, args) {
        panic!("{e}");
    }
}

/// Whether namespaces can be made here: root, the tools, and a probe that
/// makes a network namespace and mounts a tmpfs in a mount namespace in it.
fn namespaces_possible() -> Result<(), String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Err("network and mount namespaces need root".into());
    }
    let [ip, unshare] = ["ip", "unshare"].map(find_tool);
    let (Some(ip), Some(unshare)) = (ip, unshare) else {
        return Err("ip (iproute2) or unshare (util-linux) is not installed".into());
    };
    let probe = format!("pa{}probe", std::process::id() % 100_000);
    run(&ip, &["netns", "add", &probe])?;
    let mounted = run(
        &ip,
        &[
            "netns",
            "exec",
            &probe,
            unshare.to_str().unwrap_or("unshare"),
            "--mount",
            "--propagation",
            "private",
            "sh",
            "-c",
            "mount -t tmpfs polyarm-probe /dev/shm",
        ],
    );
    let _ = run(&ip, &["netns", "del", &probe]);
    mounted
}

/// How this run makes its two hosts, decided once and said once.
pub fn mode() -> Mode {
    static MODE: std::sync::OnceLock<Mode> = std::sync::OnceLock::new();
    *MODE.get_or_init(|| {
        let forced = std::env::var("POLYARM_CROSS_HOST").unwrap_or_default();
        let mode = match (forced.as_str(), namespaces_possible()) {
            ("domains", _) => Mode::Domains,
            ("netns", Err(why)) => panic!("POLYARM_CROSS_HOST=netns, but {why}"),
            ("netns" | "", Ok(())) => Mode::Namespaces,
            ("", Err(why)) => {
                eprintln!(
                    "cross-host: {why}: the halves run as two iceoryx2 domains over loopback"
                );
                Mode::Domains
            }
            (other, _) => panic!("POLYARM_CROSS_HOST={other}: expected netns or domains"),
        };
        eprintln!("cross-host: two hosts as {mode:?}");
        mode
    })
}

/// The two hosts of one test: A runs arm_sim + safety, B the planner + IK.
pub struct Hosts {
    pub mode: Mode,
    ns: String,
    /// Network namespace names (Namespaces).
    names: [String; 2],
    veth: [String; 2],
    /// Zenoh endpoint host A listens on, and the one host B connects to.
    pub listen: String,
    pub connect: String,
    /// The iceoryx2 domain of each half (Domains).
    pub domains: [String; 2],
    forwarder: Option<Forwarder>,
    children: Vec<Child>,
}

impl Hosts {
    pub fn new(ns: &str, tag: &str) -> Self {
        let mode = mode();
        // Interface names have at most 15 bytes.
        let id = std::process::id() % 100_000;
        let names = [format!("pa{id}{tag}a"), format!("pa{id}{tag}b")];
        let veth = [format!("v{id}{tag}a"), format!("v{id}{tag}b")];
        let domains = [format!("{ns}A"), format!("{ns}B")];
        let mut hosts = Hosts {
            mode,
            ns: ns.to_string(),
            names: names.clone(),
            veth: veth.clone(),
            listen: String::new(),
            connect: String::new(),
            domains,
            forwarder: None,
            children: Vec::new(),
        };
        match mode {
            Mode::Namespaces => {
                let ip = tool("ip");
                let subnet = 1 + id % 250;
                let addresses = [format!("10.213.{subnet}.1"), format!("10.213.{subnet}.2")];
                for n in &names {
                    sh(&ip, &["netns", "add", n]);
                }
                sh(
                    &ip,
                    &[
                        "link", "add", &veth[0], "type", "veth", "peer", "name", &veth[1],
                    ],
                );
                for i in 0..2 {
                    let addr = format!("{}/24", addresses[i]);
                    sh(&ip, &["link", "set", &veth[i], "netns", &names[i]]);
                    sh(
                        &ip,
                        &["-n", &names[i], "addr", "add", &addr, "dev", &veth[i]],
                    );
                    sh(&ip, &["-n", &names[i], "link", "set", &veth[i], "up"]);
                    sh(&ip, &["-n", &names[i], "link", "set", "lo", "up"]);
                }
                hosts.listen = format!("tcp/{}:7447", addresses[0]);
                hosts.connect = hosts.listen.clone();
            }
            Mode::Domains => {
                let port_a = free_port();
                let forwarder = Forwarder::start(port_a);
                hosts.listen = format!("tcp/127.0.0.1:{port_a}");
                hosts.connect = format!("tcp/127.0.0.1:{}", forwarder.port);
                hosts.forwarder = Some(forwarder);
            }
        }
        hosts
    }

    /// Starts `polyarm <args>` on `host` (0: A, 1: B). With namespaces, in a
    /// mount namespace with its own /dev/shm and /tmp/iceoryx2 (`ip netns
    /// exec`, `unshare` and the shell each exec the next, so the child's PID
    /// is polyarm's); with domains, in the half's domain.
    pub fn start(&mut self, host: usize, log: &Path, args: &[String]) {
        let mut cmd = match self.mode {
            Mode::Namespaces => {
                let script = "mount -t tmpfs -o size=256m polyarm-shm /dev/shm \
                     && mkdir -p /tmp/iceoryx2 && mount -t tmpfs polyarm-iox2 /tmp/iceoryx2 \
                     && exec \"$@\"";
                let mut c = Command::new(tool("ip"));
                c.args(["netns", "exec", &self.names[host]])
                    .arg(tool("unshare"))
                    .args(["--mount", "--propagation", "private"])
                    .args(["sh", "-c", script, "sh", POLYARM])
                    .args(args);
                c
            }
            Mode::Domains => {
                let mut c = Command::new(POLYARM);
                c.args(args).args(["--domain", &self.domains[host]]);
                c
            }
        };
        let child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(log).unwrap())
            .spawn()
            .unwrap();
        self.children.push(child);
    }

    /// Waits for both halves; their exit codes (-1: still running or killed).
    pub fn wait(&mut self, limit: Duration) -> Vec<i32> {
        let deadline = Instant::now() + limit;
        let mut codes = vec![None; self.children.len()];
        while codes.iter().any(Option::is_none) && Instant::now() < deadline {
            for (i, c) in self.children.iter_mut().enumerate() {
                if codes[i].is_none() {
                    if let Ok(Some(st)) = c.try_wait() {
                        codes[i] = Some(st.code().unwrap_or(-1));
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        codes.into_iter().map(|c| c.unwrap_or(-1)).collect()
    }

    /// Every process of `host`: those in its network namespace, or its
    /// launcher and the launcher's descendants while the launcher is unreaped
    /// (a reaped PID may be someone else's by now; a launcher that exited
    /// had stopped its stages).
    pub fn pids(&mut self, host: usize) -> Vec<i32> {
        match self.mode {
            Mode::Namespaces => Command::new(tool("ip"))
                .args(["netns", "pids", &self.names[host]])
                .output()
                .map(|o| {
                    String::from_utf8_lossy(&o.stdout)
                        .split_whitespace()
                        .filter_map(|p| p.parse().ok())
                        .collect()
                })
                .unwrap_or_default(),
            Mode::Domains => match self.children.get_mut(host) {
                Some(c) => match c.try_wait() {
                    Ok(None) => descendants(c.id() as i32),
                    _ => Vec::new(),
                },
                None => Vec::new(),
            },
        }
    }

    /// Kills every process of `host` at once (SIGKILL).
    pub fn kill_host(&mut self, host: usize) {
        let pids = self.pids(host);
        assert!(!pids.is_empty(), "host {host} has no process");
        for pid in pids {
            // SAFETY: a process this test started, or one of its children.
            unsafe { libc::kill(pid, libc::SIGKILL) };
        }
    }

    /// Host A's end of the link carries nothing for `hold`: with namespaces
    /// its veth goes down; with domains the forwarder holds every byte. Both
    /// times TCP keeps the connection and delivers what waited afterwards.
    pub fn drop_link(&self, hold: Duration) {
        match self.mode {
            Mode::Namespaces => {
                let ip = tool("ip");
                sh(
                    &ip,
                    &["-n", &self.names[0], "link", "set", &self.veth[0], "down"],
                );
                std::thread::sleep(hold);
                sh(
                    &ip,
                    &["-n", &self.names[0], "link", "set", &self.veth[0], "up"],
                );
            }
            Mode::Domains => {
                let f = self.forwarder.as_ref().expect("domains have a forwarder");
                f.held.store(true, Ordering::SeqCst);
                std::thread::sleep(hold);
                f.held.store(false, Ordering::SeqCst);
            }
        }
    }

    /// Ends both hosts, cleans what a killed one left (the next clean of its
    /// domain removes it, which this proves), then checks that nothing of the
    /// test's namespace or domains is left in /dev/shm or /tmp/iceoryx2.
    pub fn close(mut self, killed: Option<usize>) {
        self.end();
        if let (Mode::Domains, Some(host)) = (self.mode, killed) {
            let domain = &self.domains[host];
            assert!(
                !crate::common::leftovers(domain).is_empty(),
                "killed host {host} left no file: nothing to prove"
            );
            crate::common::clean(domain);
        }
        assert_no_leftovers(&self.ns);
        for d in &self.domains {
            assert_no_leftovers(d);
        }
    }

    /// The launchers first (SIGTERM: they stop their stages in order), then
    /// whatever outlived them, by PID.
    fn end(&mut self) {
        for c in &mut self.children {
            if matches!(c.try_wait(), Ok(None)) {
                // SAFETY: our own child, not yet reaped.
                unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            }
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline
            && self
                .children
                .iter_mut()
                .any(|c| matches!(c.try_wait(), Ok(None)))
        {
            std::thread::sleep(Duration::from_millis(50));
        }
        for host in 0..2 {
            for pid in self.pids(host) {
                // SAFETY: a process in a namespace only this test uses, or a
                // descendant of a launcher it started.
                unsafe { libc::kill(pid, libc::SIGKILL) };
            }
        }
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        if self.mode == Mode::Namespaces {
            let ip = tool("ip");
            for n in &self.names {
                let _ = run(&ip, &["netns", "del", n]);
            }
        }
        self.forwarder = None;
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        self.end();
    }
}

/// `root` and every process below it, found through /proc (parents first).
fn descendants(root: i32) -> Vec<i32> {
    let parents: Vec<(i32, i32)> = std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let pid: i32 = e.file_name().to_str()?.parse().ok()?;
            let stat = std::fs::read_to_string(e.path().join("stat")).ok()?;
            // The name may hold spaces or parentheses: the fields after the last ')'.
            let ppid = stat
                .rsplit_once(')')?
                .1
                .split_whitespace()
                .nth(1)?
                .parse()
                .ok()?;
            Some((pid, ppid))
        })
        .collect();
    if !parents.iter().any(|&(pid, _)| pid == root) {
        return Vec::new();
    }
    let mut found = vec![root];
    let mut i = 0;
    while i < found.len() {
        let p = found[i];
        found.extend(parents.iter().filter(|&&(_, pp)| pp == p).map(|&(c, _)| c));
        i += 1;
    }
    found
}

/// A loopback port free a moment ago (Zenoh binds it; a clash fails the test loudly).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap()
}

/// Relays TCP from its own loopback port to `127.0.0.1:target`; while `held`,
/// it carries no byte (what it read waits), as a downed link under TCP.
struct Forwarder {
    port: u16,
    held: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    streams: Arc<Mutex<Vec<TcpStream>>>,
}

impl Forwarder {
    fn start(target: u16) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let port = listener.local_addr().unwrap().port();
        let held = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let streams = Arc::new(Mutex::new(Vec::new()));
        let (h, s, st) = (held.clone(), stop.clone(), streams.clone());
        std::thread::spawn(move || {
            while !s.load(Ordering::SeqCst) {
                match listener.accept() {
                    Ok((inbound, _)) => {
                        let _ = inbound.set_nonblocking(false);
                        let Ok(outbound) = TcpStream::connect(("127.0.0.1", target)) else {
                            continue;
                        };
                        let _ = inbound.set_nodelay(true);
                        let _ = outbound.set_nodelay(true);
                        let mut all = st.lock().unwrap();
                        for (from, to) in [(&inbound, &outbound), (&outbound, &inbound)] {
                            let (Ok(from), Ok(to)) = (from.try_clone(), to.try_clone()) else {
                                continue;
                            };
                            let held = h.clone();
                            std::thread::spawn(move || relay(from, to, &held));
                        }
                        all.push(inbound);
                        all.push(outbound);
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(10)),
                }
            }
        });
        Forwarder {
            port,
            held,
            stop,
            streams,
        }
    }
}

fn relay(mut from: TcpStream, mut to: TcpStream, held: &AtomicBool) {
    let mut buf = vec![0u8; 64 * 1024];
    while let Ok(n) = from.read(&mut buf) {
        if n == 0 {
            break;
        }
        while held.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(1));
        }
        if to.write_all(&buf[..n]).is_err() {
            break;
        }
    }
    let _ = to.shutdown(Shutdown::Write);
}

impl Drop for Forwarder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.held.store(false, Ordering::SeqCst);
        for s in self.streams.lock().unwrap().iter() {
            let _ = s.shutdown(Shutdown::Both);
        }
    }
}
