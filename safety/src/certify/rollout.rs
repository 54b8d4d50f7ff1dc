//! The certificate's plans rolled out tick by tick: the command held for m
//! ticks, then the drive's brake until nothing watched can still breach,
//! with the exact checks each tick needs and the probe where the last
//! refusal breached.

use super::geometry::self_clearance;
use super::{has_room, Breach, Certifier};

impl Certifier {
    /// One plan: `command` for `m` ticks, then the brake until no watched
    /// link, pair or joint can still breach.
    pub(super) fn plan(
        &mut self,
        joints: &[f64],
        velocity: &[f64],
        command: &[f64],
        m: u32,
    ) -> Result<(), Breach> {
        self.q.copy_from_slice(joints);
        self.v.copy_from_slice(velocity);
        self.travel.fill(0.0);
        self.unsettled_link = None;
        // Each watched link starts from its exact clearance at tick 0.
        self.arm.joint_positions_into(joints, &mut self.points);
        for k in 0..self.watched.len() {
            let j = self.watched[k];
            self.link_clearance[j] = self.link_clearance_now(j);
            self.link_bound_then[j] = 0.0;
        }
        for pair in &mut self.pairs {
            pair.clearance = pair.clearance_at_start;
            pair.bound_then = 0.0;
        }
        let mut self_then = (f64::INFINITY, 0.0);
        if self.check_self {
            self_then = (self_clearance(&self.points, f64::INFINITY), 0.0);
        }
        for tick in 1..=self.max_ticks {
            let holding = tick as u32 <= m;
            if !self.spend_tick() {
                return Err(Breach::OverBudget);
            }
            self.advance(command, holding);
            self.counts.plan_ticks += 1;
            self.link_bounds();
            self.check_tick(m, tick, &mut self_then)?;
            if !holding && self.settled(self_then) {
                return Ok(());
            }
        }
        Err(Breach::Unsettled)
    }

    /// One tick of a plan: `command` while `holding`, else the drive's brake.
    fn advance(&mut self, command: &[f64], holding: bool) {
        for i in 0..self.q.len() {
            let before = self.q[i];
            if holding {
                self.v[i] = kinematics::drive::lagged(self.v[i], command[i], self.drive.blend);
            } else {
                let u = kinematics::braked(self.v[i], self.drive.brake_step[i]);
                self.v[i] = kinematics::drive::lagged(self.v[i], u, self.drive.blend);
            }
            self.q[i] += self.v[i] * self.drive.dt;
            self.travel[i] += (self.q[i] - before).abs();
        }
    }

    /// Where the last refused command breached is where a command beside it
    /// (a share of it, or the next cycle's) likeliest breaches too: run that
    /// plan to that tick, joints only, and check that link there. A breach
    /// found is a real tick of a real plan, so refusing on it is exact; none
    /// found leaves the full check to decide. Costs the tick count in
    /// integration steps and one set of joint positions.
    pub(super) fn breaches_where_last_did(
        &mut self,
        velocity: &[f64],
        command: &[f64],
    ) -> Option<Breach> {
        let (m, tick, link) = self.last_breach_at?;
        if m > self.drive.hold_ticks + 1
            || tick == 0
            || tick > self.max_ticks
            || link >= self.q.len()
        {
            return None;
        }
        self.q.copy_from_slice(&self.start_joints);
        self.v.copy_from_slice(velocity);
        for t in 1..=tick {
            if !self.spend_tick() {
                return None;
            }
            self.advance(command, t as u32 <= m);
        }
        self.travel.fill(0.0);
        self.points_at_q();
        let d = self.link_clearance_now(link);
        self.counts.link_checks += 1;
        if d >= self.margin {
            // Nothing there now: the full check decides, and the hint retires.
            self.last_breach_at = None;
        }
        (d < self.margin).then_some(Breach::Obstacle {
            hold: m - 1,
            tick,
            link,
            clearance: d,
        })
    }

    /// The exact checks one plan tick needs: each watched link, pair and
    /// joint whose bound since its last exact check reaches its room. The
    /// joint positions at the tick are computed once, by the first check
    /// that needs them.
    fn check_tick(
        &mut self,
        m: u32,
        tick: usize,
        self_then: &mut (f64, f64),
    ) -> Result<(), Breach> {
        let mut have_points = false;
        self.check_watched_links(m, tick, &mut have_points)?;
        if !self.pairs.is_empty() {
            self.check_watched_pairs(m, tick, &mut have_points)?;
        }
        if self.check_self {
            self.check_whole_arm(m, tick, have_points, self_then)?;
        }
        if self.check_position {
            self.check_positions(m, tick)?;
        }
        Ok(())
    }

    /// Each watched link whose bound since its last exact check reaches its
    /// margin, checked exactly against every segment.
    fn check_watched_links(
        &mut self,
        m: u32,
        tick: usize,
        have_points: &mut bool,
    ) -> Result<(), Breach> {
        for k in 0..self.watched.len() {
            let j = self.watched[k];
            let moved = self.bound[j] - self.link_bound_then[j];
            if self.link_clearance[j] - moved >= self.margin {
                continue;
            }
            if !*have_points {
                self.points_at_q();
                *have_points = true;
            }
            let d = self.link_clearance_now(j);
            self.counts.link_checks += 1;
            if d < self.margin {
                return Err(Breach::Obstacle {
                    hold: m - 1,
                    tick,
                    link: j,
                    clearance: d,
                });
            }
            self.link_clearance[j] = d;
            self.link_bound_then[j] = self.bound[j];
        }
        Ok(())
    }

    /// Each watched pair whose relative bound since its last exact check
    /// reaches the self margin, checked exactly.
    fn check_watched_pairs(
        &mut self,
        m: u32,
        tick: usize,
        have_points: &mut bool,
    ) -> Result<(), Breach> {
        for k in 0..self.pairs.len() {
            let pair = self.pairs[k];
            let (i, j) = (pair.i as usize, pair.j as usize);
            let bound = self.pair_bound(i, j);
            if pair.clearance - (bound - pair.bound_then) >= self.self_margin {
                continue;
            }
            if !*have_points {
                self.points_at_q();
                *have_points = true;
            }
            let d = kinematics::collision::segment_distance(
                self.points[i],
                self.points[i + 1],
                self.points[j],
                self.points[j + 1],
            );
            self.counts.link_checks += 1;
            if d < self.self_margin {
                return Err(Breach::SelfContact {
                    hold: m - 1,
                    tick,
                    clearance: d,
                });
            }
            self.pairs[k].clearance = d;
            self.pairs[k].bound_then = bound;
        }
        Ok(())
    }

    /// The whole-arm self check (too many pairs to watch one by one): every
    /// pair at once when twice the widest bound since the last one
    /// (`self_then`: its clearance, and the widest bound then) reaches the
    /// self margin.
    fn check_whole_arm(
        &mut self,
        m: u32,
        tick: usize,
        have_points: bool,
        self_then: &mut (f64, f64),
    ) -> Result<(), Breach> {
        let widest = self.bound.iter().copied().fold(0.0, f64::max);
        if self_then.0 - 2.0 * (widest - self_then.1) < self.self_margin {
            if !have_points {
                self.points_at_q();
            }
            let s = self_clearance(&self.points, f64::INFINITY);
            if s < self.self_margin {
                return Err(Breach::SelfContact {
                    hold: m - 1,
                    tick,
                    clearance: s,
                });
            }
            *self_then = (s, widest);
        }
        Ok(())
    }

    /// The first joint outside its hard position bounds at this tick.
    fn check_positions(&self, m: u32, tick: usize) -> Result<(), Breach> {
        let n = self.arm.links();
        if let Some(joint) =
            (0..n).find(|&i| self.q[i] < self.position_min[i] || self.q[i] > self.position_max[i])
        {
            return Err(Breach::Position {
                hold: m - 1,
                tick,
                joint,
            });
        }
        Ok(())
    }

    /// Whether the rest of a braking plan can breach nothing: each joint's
    /// remaining travel bounded by the brake from its present speed.
    fn settled(&mut self, self_then: (f64, f64)) -> bool {
        let n = self.arm.links();
        // The link that kept the last tick unsettled likeliest keeps this one
        // so too: one pass over its joints says so without the whole test.
        if let Some(j) = self.unsettled_link {
            let l = self.arm.link_length();
            let mut bound = 0.0;
            for i in 0..=j {
                let rest = self.drive.brake_travel_bound(i, self.v[i].abs());
                bound += (j - i + 1) as f64 * (self.travel[i] + rest);
            }
            if self.link_clearance[j] - (l * bound - self.link_bound_then[j]) < self.margin {
                return false;
            }
        }
        // travel ← travel so far + what the brake may still add.
        let mut position_ok = true;
        for i in 0..n {
            let rest = self.drive.brake_travel_bound(i, self.v[i].abs());
            self.rest[i] = rest;
            if self.check_position
                && (self.q[i] - rest < self.position_min[i]
                    || self.q[i] + rest > self.position_max[i])
            {
                position_ok = false;
            }
            self.travel[i] += rest;
        }
        self.link_bounds();
        self.unsettled_link = self.watched.iter().copied().find(|&j| {
            !has_room(
                self.link_clearance[j] - (self.bound[j] - self.link_bound_then[j]),
                self.margin,
            )
        });
        let links_ok = self.unsettled_link.is_none();
        let widest = self.bound.iter().copied().fold(0.0, f64::max);
        let mut self_ok =
            !self.check_self || self_then.0 - 2.0 * (widest - self_then.1) >= self.self_margin;
        if self_ok && links_ok && !self.pairs.is_empty() {
            self_ok = self.pairs.iter().all(|p| {
                let bound = self.pair_bound(p.i as usize, p.j as usize);
                p.clearance - (bound - p.bound_then) >= self.self_margin
            });
        }
        // Undo the look-ahead: the plan goes on from the travel so far.
        for i in 0..n {
            self.travel[i] -= self.rest[i];
        }
        // The next tick writes the bounds anew from the travel so far.
        links_ok && self_ok && position_ok
    }
}
