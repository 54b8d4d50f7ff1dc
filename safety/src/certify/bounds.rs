//! The conservative-advancement bounds of the certificate: how far any
//! point of a link, or of one link relative to another, can have moved for
//! the joints' travel, and the screen that uses them to pick the links,
//! pairs and joints the plans must watch.

use super::{has_room, Breach, Certifier, WatchedPair};

impl Certifier {
    /// Which links, pairs and joints the bound over every plan (`self.travel`)
    /// leaves unsettled at `joints`; a breach already at tick 0.
    pub(super) fn screen(&mut self, joints: &[f64]) -> Result<(), Breach> {
        let n = self.arm.links();
        self.link_bounds();
        self.arm.joint_positions_into(joints, &mut self.points);
        self.watched.clear();
        self.pairs.clear();
        self.check_self = false;
        for j in 0..n {
            let d = self.link_clearance_now(j);
            if d < self.margin {
                return Err(Breach::Obstacle {
                    hold: 0,
                    tick: 0,
                    link: j,
                    clearance: d,
                });
            }
            // A NaN bound is watched, never settled.
            if !has_room(d - self.bound[j], self.margin) {
                self.watched.push(j);
            }
        }
        self.check_position = (0..n).any(|i| {
            joints[i] - self.travel[i] < self.position_min[i]
                || joints[i] + self.travel[i] > self.position_max[i]
        });
        let l = self.arm.link_length();
        for i in 0..n {
            let (a0, a1) = (self.points[i], self.points[i + 1]);
            let mid_a = (a0 + a1) * 0.5;
            // Σ_{k>i} t_k: from link j to link j + s the pair bound grows by at
            // most s·l·that, and the midpoints' distance shrinks by at most s·l.
            let beyond = self.prefix[n][0] - self.prefix[i + 1][0];
            let mut j = i + 2;
            while j < n {
                let bound = self.pair_bound(i, j);
                // Midpoints closer than l + reach: an exact check decides.
                let reach = l + self.self_margin + bound;
                let (b0, b1) = (self.points[j], self.points[j + 1]);
                let apart = ((b0 + b1) * 0.5 - mid_a).norm();
                if apart >= reach {
                    // The next links with s·l·(1 + beyond) ≤ apart − reach
                    // cannot be nearer than their own reach either.
                    let skip = (apart - reach) / (l * (1.0 + beyond) * (1.0 + 1e-12));
                    j += 1 + (skip.min(n as f64) as usize);
                    continue;
                }
                let d = kinematics::collision::segment_distance(a0, a1, b0, b1);
                if d < self.self_margin {
                    return Err(Breach::SelfContact {
                        hold: 0,
                        tick: 0,
                        clearance: d,
                    });
                }
                if d - bound >= self.self_margin {
                    j += 1;
                    continue;
                }
                if self.pairs.len() == self.pairs.capacity() {
                    self.check_self = true;
                } else {
                    self.pairs.push(WatchedPair {
                        i: i as u32,
                        j: j as u32,
                        clearance_at_start: d,
                        clearance: d,
                        bound_then: 0.0,
                    });
                }
                j += 1;
            }
        }
        if self.check_self {
            self.pairs.clear();
        }
        Ok(())
    }

    /// bound_j = l·Σ_{i≤j} (j − i + 1)·travel_i, for every link j (0-based:
    /// link j spans joints 0..=j): how far any point of link j can have
    /// moved. In the same pass, `prefix[i]` = (Σ_{k<i} t_k, Σ_{k<i} k·t_k),
    /// from which [`Self::pair_bound`] reads the relative bound of a pair.
    pub(super) fn link_bounds(&mut self) {
        let l = self.arm.link_length();
        let (mut s1, mut s2) = (0.0, 0.0);
        self.prefix[0] = [0.0; 2];
        for j in 0..self.travel.len() {
            // Σ (j − i + 1)·t_i = (j + 1)·Σ t_i − Σ i·t_i.
            s1 += self.travel[j];
            s2 += j as f64 * self.travel[j];
            self.prefix[j + 1] = [s1, s2];
            // A few ulps more: the difference of sums rounds.
            self.bound[j] = l * ((j as f64 + 1.0) * s1 - s2) * (1.0 + 1e-12);
        }
    }

    /// How far a point of link j can have moved relative to link i (i < j),
    /// from `self.prefix` (as of the last `link_bounds`): joints 0..=i turn both links together, and joint
    /// k in i+1..=j turns link j about a point at most (j − k + 1)·l away, so
    /// the bound is l·Σ_{k=i+1..=j} (j − k + 1)·t_k.
    pub(super) fn pair_bound(&self, i: usize, j: usize) -> f64 {
        let ([a1, a2], [b1, b2]) = (self.prefix[i + 1], self.prefix[j + 1]);
        self.arm.link_length() * ((j as f64 + 1.0) * (b1 - a1) - (b2 - a2)) * (1.0 + 1e-12)
    }
}
