//! The most /dev/shm a stack can hold: every topic's data segment at the QoS
//! of [`crate::topics`], plus the namespace's management segments. The
//! launcher checks it against the free space before a run and reports it.

use crate::messages::{
    CommandHeader, ReferenceHeader, SetpointMsg, StateHeader, TraceHeader, TrackingMsg,
};
use crate::namespace::Namespace;
use crate::topics::{Topic, ALL, BUFFER, REFERENCE, SETPOINT, STATE, TRACE, TRACKING};

/// Per-sample bookkeeping iceoryx2 adds, with alignment, as an upper bound, bytes.
const SAMPLE_OVERHEAD_BOUND: u64 = 256;
/// Management segments of the namespace (nodes, services, events, connections),
/// an upper bound of the ~0.2 MiB measured with 4 nodes, bytes.
const MANAGEMENT_BOUND: u64 = 1 << 20;

/// Upper bound of the /dev/shm bytes a stack of `links` links holds: each
/// publisher's data segment holds every sample its subscribers may buffer or
/// borrow, plus its own loans, each sample a header, the slice and overhead;
/// the topics that cross to another half in `ns` hold the link's too.
/// It is 2.4 MiB at n = 6 and 42.9 MiB at n = 1024 (the command's header
/// holds its binding links since 2026-12-25); the bottle test checks the
/// measured size against it, and the footprint result in docs/results has
/// both per n as they were on 2026-12-13.
pub fn shm_bound_bytes(links: usize, ns: &Namespace) -> u64 {
    let header = |t: &Topic| -> usize {
        match t.path {
            p if p == STATE.path => std::mem::size_of::<StateHeader>(),
            p if p == SETPOINT.path => std::mem::size_of::<SetpointMsg>(),
            p if p == REFERENCE.path => std::mem::size_of::<ReferenceHeader>(),
            p if p == TRACE.path => std::mem::size_of::<TraceHeader>(),
            p if p == TRACKING.path => std::mem::size_of::<TrackingMsg>(),
            _ => std::mem::size_of::<CommandHeader>(),
        }
    };
    let data: u64 = ALL
        .iter()
        .map(|t| {
            let extra = ns.extra_ports(t);
            let subscribers = t.max_subscribers + extra.subscribers;
            let publishers = (1 + extra.publishers) as u64;
            let samples = publishers * (subscribers * (BUFFER + 2) + 2) as u64;
            let payload = (header(t) + t.values_per_link * links * 8) as u64;
            samples * (payload + SAMPLE_OVERHEAD_BOUND)
        })
        .sum();
    data + MANAGEMENT_BOUND
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shared-memory bound grows with n through the slices only, and a 64 MiB
    /// /dev/shm holds the bound at n = 1024.
    #[test]
    fn shm_bound_is_linear_in_links_and_fits_64_mib_at_1024() {
        let ns = Namespace::local("bound");
        let b = |n| shm_bound_bytes(n, &ns);
        let per_link = (b(1024) - b(6)) as f64 / 1018.0;
        // 6 STATE subscribers × 130 samples × 2 values + 4 × 130 × 3 (reference)
        // + 4 × 130 × 1 (command) + 3 × 130 × 4 (trace), × 8 bytes.
        let expected = ((6 * 130 + 2) * 2 + (4 * 130 + 2) * 3 + (4 * 130 + 2) + (3 * 130 + 2) * 4)
            as f64
            * 8.0;
        assert!(
            (per_link - expected).abs() < 1e-9,
            "{per_link} vs {expected}"
        );
        assert!(b(1024) < 64 << 20, "{}", b(1024));
    }
}
