//! `polyarm clean`: removes what a finished (or killed) stack left in
//! /dev/shm and /tmp/iceoryx2, and only what dead nodes left while one runs.

use std::process::ExitCode;

/// Cleans `namespace`; exit code 1 while nodes of it still run.
pub fn run(namespace: &str) -> anyhow::Result<ExitCode> {
    let c = bus::Namespace::local(namespace).clean()?;
    if c.alive > 0 {
        eprintln!("namespace '{namespace}' has {} running node(s): removed only what dead nodes left ({})", c.alive, c.dead_removed);
        return Ok(ExitCode::from(1));
    }
    println!(
        "namespace '{namespace}': removed {} dead node(s), {} orphaned service config(s), global segment removed: {}",
        c.dead_removed, c.orphaned_services, c.segment_removed
    );
    Ok(ExitCode::SUCCESS)
}
