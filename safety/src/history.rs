//! The last few arm states by cycle, so a reference is filtered against the
//! state it was computed from. After a stall the pipeline drains a backlog of
//! references; pairing an old reference with the newest state would read the
//! arm's progress since then as an error and command it backwards.

/// Fixed-capacity ring of (cycle, q, q̇); no allocation after `new`.
pub struct StateHistory {
    n: usize,
    cycles: Vec<Option<u64>>,
    joints: Vec<f64>,
    velocities: Vec<f64>,
}

impl StateHistory {
    /// Room for `capacity` states of `n` joints.
    pub fn new(n: usize, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            n,
            cycles: vec![None; capacity],
            joints: vec![0.0; capacity * n],
            velocities: vec![0.0; capacity * n],
        }
    }

    /// Stores the state of `cycle`, replacing the one `capacity` cycles older.
    pub fn push(&mut self, cycle: u64, joints: &[f64], velocities: &[f64]) {
        if joints.len() != self.n || velocities.len() != self.n {
            return;
        }
        let slot = (cycle % self.cycles.len() as u64) as usize;
        self.cycles[slot] = Some(cycle);
        self.joints[slot * self.n..(slot + 1) * self.n].copy_from_slice(joints);
        self.velocities[slot * self.n..(slot + 1) * self.n].copy_from_slice(velocities);
    }

    /// (q, q̇) of `cycle`, if still held.
    pub fn get(&self, cycle: u64) -> Option<(&[f64], &[f64])> {
        let slot = (cycle % self.cycles.len() as u64) as usize;
        (self.cycles[slot] == Some(cycle)).then(|| {
            (
                &self.joints[slot * self.n..(slot + 1) * self.n],
                &self.velocities[slot * self.n..(slot + 1) * self.n],
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_the_last_capacity_cycles_only() {
        let mut h = StateHistory::new(2, 4);
        for c in 0..10u64 {
            let v = c as f64;
            h.push(c, &[v, -v], &[2.0 * v, 0.0]);
        }
        for c in 0..6 {
            assert!(h.get(c).is_none(), "cycle {c} should be gone");
        }
        for c in 6..10u64 {
            let (q, qd) = h.get(c).unwrap();
            assert_eq!(q, &[c as f64, -(c as f64)]);
            assert_eq!(qd[0], 2.0 * c as f64);
        }
        assert!(h.get(10).is_none());
        h.push(3, &[1.0], &[1.0]);
        assert!(h.get(3).is_none(), "a wrong-sized state is not stored");
    }
}
