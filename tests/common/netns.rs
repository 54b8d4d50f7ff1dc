//! A network namespace of a test's own (root and iproute2's `ip`): the
//! tests that open a socket use only its loopback, never the host's.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// `tool` on PATH or in the usual system folders.
pub fn find_tool(tool: &str) -> Option<PathBuf> {
    let path = std::env::var("PATH").unwrap_or_default();
    let found = path
        .split(':')
        .chain(["/usr/local/sbin", "/usr/sbin", "/sbin", "/usr/bin", "/bin"])
        .map(|d| Path::new(d).join(tool))
        .find(|p| p.is_file());
    found
}

/// A network namespace, deleted when dropped.
pub struct NetNs {
    ip: PathBuf,
    name: String,
}

impl NetNs {
    /// Makes one with its loopback up, or says why it cannot.
    pub fn new(tag: &str) -> Result<Self, String> {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return Err("a network namespace needs root".into());
        }
        let ip = find_tool("ip").ok_or("ip (iproute2) is not installed")?;
        let name = format!("pa{}{tag}", std::process::id() % 100_000);
        let ns = NetNs { ip, name };
        ns.ip(&["netns", "add", &ns.name])?;
        ns.ip(&["-n", &ns.name, "link", "set", "lo", "up"])?;
        Ok(ns)
    }

    fn ip(&self, args: &[&str]) -> Result<(), String> {
        let out = Command::new(&self.ip)
            .args(args)
            .output()
            .map_err(|e| e.to_string())?;
        if out.status.success() {
            Ok(())
        } else {
            Err(format!(
                "ip {args:?}: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ))
        }
    }

    /// TCP buffers of at most 16 KiB each way in this namespace only (the
    /// sysctls are the namespace's own): a client that stops reading fills
    /// them within milliseconds, not after megabytes.
    pub fn small_tcp_buffers(&self) -> Result<(), String> {
        for key in ["tcp_rmem", "tcp_wmem"] {
            let out = self
                .command("sh")
                .args([
                    "-c",
                    &format!("echo '4096 8192 16384' > /proc/sys/net/ipv4/{key}"),
                ])
                .output()
                .map_err(|e| e.to_string())?;
            if !out.status.success() {
                return Err(format!(
                    "{key}: {}",
                    String::from_utf8_lossy(&out.stderr).trim()
                ));
            }
        }
        Ok(())
    }

    /// `program args` inside the namespace (`ip netns exec` execs it: the
    /// child's PID is the program's).
    pub fn command(&self, program: &str) -> Command {
        let mut c = Command::new(&self.ip);
        c.args(["netns", "exec", &self.name, program]);
        c
    }
}

impl Drop for NetNs {
    fn drop(&mut self) {
        let _ = self.ip(&["netns", "del", &self.name]);
    }
}

/// Waits for `child` up to `deadline`; past it asks it to stop (SIGTERM, by
/// PID: `polyarm run` then stops its stack and cleans its namespace), kills
/// it after a grace period if it has not, and fails.
pub fn wait_until(child: &mut Child, what: &str, deadline: Instant) -> i32 {
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            return status.code().unwrap_or(-1);
        }
        if Instant::now() > deadline {
            // SAFETY: the PID is of our own child, not yet reaped.
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            let grace = Instant::now() + STOP_GRACE;
            while Instant::now() < grace {
                if let Ok(Some(_)) = child.try_wait() {
                    panic!("{what} did not end in time (stopped by SIGTERM)");
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not end in time (killed)");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// How long a child past its deadline has to stop after SIGTERM.
const STOP_GRACE: Duration = Duration::from_secs(15);
