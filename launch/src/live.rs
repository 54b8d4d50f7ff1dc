//! How `polyarm run --live` starts its viewer (`polyarm node viewer`, an
//! observer beside the recorder) and waits for it at the end.

use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

/// How long the viewer may take to tap every topic and listen.
const READY_TIMEOUT: Duration = Duration::from_secs(10);

/// A running viewer and the address it listens on.
pub struct Live {
    pub child: Child,
    pub addr: SocketAddr,
}

/// Starts `polyarm node viewer` on `listen` and waits until it taps every
/// topic and listens.
///
/// # Errors
/// The viewer cannot start, or exits (a taken port: its one line) or
/// stalls before it is ready.
pub fn start_viewer(
    exe: &Path,
    run_dir: &Path,
    config_path: &Path,
    task_path: &Path,
    listen: SocketAddr,
) -> anyhow::Result<Live> {
    let ready = run_dir.join("viewer.ready");
    let log_path = run_dir.join("viewer.log");
    let mut cmd = Command::new(exe);
    cmd.arg("node")
        .arg("viewer")
        .arg("--config")
        .arg(config_path)
        .arg("--report")
        .arg(run_dir.join("viewer.json"))
        .arg("--task")
        .arg(task_path)
        .arg("--listen")
        .arg(listen.to_string())
        .arg("--ready")
        .arg(&ready);
    let log = std::fs::File::create(&log_path)?;
    cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(log);
    {
        use std::os::unix::process::CommandExt;
        // Its own process group: the stack's ordered stop never reaches it.
        cmd.process_group(0);
    }
    let mut child = cmd.spawn().context("starting the live viewer")?;
    let since = Instant::now();
    loop {
        if let Some(addr) = read_ready(&ready) {
            let _ = std::fs::remove_file(&ready);
            return Ok(Live { child, addr });
        }
        if let Ok(Some(status)) = child.try_wait() {
            let why = crate::supervisor::last_error_line(&log_path).unwrap_or_default();
            bail!(
                "the live viewer {} before it was ready {why}",
                crate::supervisor::describe(status)
            );
        }
        if since.elapsed() > READY_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            bail!(
                "the live viewer was not ready within {} s",
                READY_TIMEOUT.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The address in a complete `--ready` file.
fn read_ready(path: &Path) -> Option<SocketAddr> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}
