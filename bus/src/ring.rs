//! A fixed ring of rows keyed by cycle: the last `capacity` keys, each with a
//! header and `width` values. `safety` keeps the references ahead in one (by
//! task cycle) and its recent states in another (by pipeline cycle); the IK
//! keeps what it sent, to send it again when the planner repeats a window.
//! No allocation after `new`.

/// Rows of `width` values under keys `k`, in slot `k mod capacity`.
pub struct KeyedRing<H: Copy> {
    width: usize,
    keys: Vec<Option<i64>>,
    headers: Vec<H>,
    values: Vec<f64>,
}

impl<H: Copy + Default> KeyedRing<H> {
    /// Room for `capacity` (at least 1) rows of `width` values.
    pub fn new(width: usize, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            width,
            keys: vec![None; capacity],
            headers: vec![H::default(); capacity],
            values: vec![0.0; capacity * width],
        }
    }

    fn slot(&self, key: i64) -> usize {
        key.rem_euclid(self.keys.len() as i64) as usize
    }

    /// Stores `values` under `key`, replacing what its slot held (the same key
    /// again, or one `capacity` keys away). A row of the wrong width is not
    /// stored; returns whether it was.
    pub fn insert(&mut self, key: i64, header: H, values: &[f64]) -> bool {
        if values.len() != self.width {
            return false;
        }
        let slot = self.slot(key);
        self.keys[slot] = Some(key);
        self.headers[slot] = header;
        self.values[slot * self.width..(slot + 1) * self.width].copy_from_slice(values);
        true
    }

    /// The row of `key`, if still held.
    pub fn get(&self, key: i64) -> Option<(&H, &[f64])> {
        let slot = self.slot(key);
        (self.keys[slot] == Some(key)).then(|| {
            (
                &self.headers[slot],
                &self.values[slot * self.width..(slot + 1) * self.width],
            )
        })
    }

    /// Forgets every row.
    pub fn clear(&mut self) {
        self.keys.fill(None);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_the_last_capacity_keys_only() {
        let mut r: KeyedRing<u32> = KeyedRing::new(2, 4);
        for k in -1..10i64 {
            let v = k as f64;
            assert!(r.insert(k, k as u32, &[v, -v]));
        }
        for k in -1..6 {
            assert!(r.get(k).is_none(), "key {k} should be gone");
        }
        for k in 6..10i64 {
            let (h, row) = r.get(k).unwrap();
            assert_eq!((*h, row), (k as u32, &[k as f64, -(k as f64)][..]));
        }
        assert!(r.get(10).is_none());
        assert!(!r.insert(3, 0, &[1.0]), "a row of the wrong width");
        assert!(r.get(3).is_none());
        r.insert(-2, 7, &[0.5, 0.5]);
        assert_eq!(
            r.get(-2).map(|(h, _)| *h),
            Some(7),
            "negative keys have slots"
        );
        r.clear();
        assert!(r.get(9).is_none());
    }
}
