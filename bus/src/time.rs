//! Monotonic time stamps shared by all processes (CLOCK_MONOTONIC is system-wide).

/// Nanoseconds on CLOCK_MONOTONIC.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// `later − earlier` of two stamps, µs; NaN when either stamp is missing (0).
pub fn stamp_gap_us(later: u64, earlier: u64) -> f64 {
    if later == 0 || earlier == 0 {
        f64::NAN
    } else {
        (later as f64 - earlier as f64) * 1e-3
    }
}

/// The smallest distance of a joint angle in `q` to its position limits
/// `[qmin, qmax]`, rad (over the joints all three cover; +∞ for none).
pub fn position_margin_rad(q: &[f64], qmin: &[f64], qmax: &[f64]) -> f64 {
    q.iter()
        .zip(qmin.iter().zip(qmax))
        .map(|(q, (lo, hi))| (q - lo).min(hi - q))
        .fold(f64::INFINITY, f64::min)
}
