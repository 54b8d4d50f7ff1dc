//! Footprint of a running stack: peak RSS of each child from /proc, and the bytes
//! its namespace holds in /dev/shm and /tmp/iceoryx2 (found by its file prefix).

use std::collections::BTreeMap;
use std::os::unix::fs::MetadataExt;
use std::path::Path;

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

impl Footprint {
    /// Takes one sample of `children` (role, pid) and of the namespace's files.
    pub fn sample(&mut self, children: &[(&str, u32)], namespace: &str) {
        for (role, pid) in children {
            if let Some(kib) = vm_hwm_kib(*pid) {
                let slot = self.peak_rss_kib.entry(role.to_string()).or_default();
                *slot = (*slot).max(kib);
            }
        }
        let prefix = bus::topics::file_prefix(namespace);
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
}
