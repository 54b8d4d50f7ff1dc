//! An independent monitor of obstacle and self clearance, run by the simulated
//! arm on every tick. Each tick it measures the distance from every link to
//! every obstacle segment and between every pair of links that share no joint,
//! and books each tick on which some pair came closer than its margin.
//!
//! It only counts and reports: it never changes, clamps or rejects a command,
//! so a clearance violation let through upstream is seen, never hidden.
//!
//! Its geometry (segment–segment distance, the sweep-and-prune of link pairs)
//! is written here on purpose and shares no code with `kinematics::collision`,
//! which the safety filter uses: the monitor exists to catch that code's
//! mistakes, so it must not inherit them.

use nalgebra::Vector2;
use serde::Serialize;

/// Shortfall below the margin allowed for floating-point differences between geometry codes, m.
pub const TOLERANCE_M: f64 = 1e-6;

/// Smallest prune distance of the self check, m. The self check examines
/// every pair of links whose distance may be below the prune distance
/// `max(self_margin_m, SELF_PRUNE_FLOOR_M)`, so the self clearance reported is
/// exact up to at least 5 cm even with a zero self margin.
pub const SELF_PRUNE_FLOOR_M: f64 = 0.05;

/// Violations of one kind, over the run.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct ClearanceViolations {
    /// Ticks on which some pair was closer than the margin − TOLERANCE_M
    /// (at most one per tick), or on which a position was not finite.
    pub count: u64,
    /// Largest shortfall below the margin seen on a counted tick, m (0 when
    /// none; ∞ after a non-finite position).
    pub worst_m: f64,
    /// Smallest clearance seen, m (None before the first check, or nothing to
    /// check: no obstacles / n < 3; ticks with a non-finite position are not
    /// included, they are in `count`).
    ///
    /// For `obstacles` it is exact. For `self_links` it is the minimum over the
    /// pairs the sweep-and-prune examined, saturated at the prune distance
    /// `max(self_margin_m, SELF_PRUNE_FLOOR_M)`: each tick's value is exactly
    /// min(true minimum, prune distance). A value below the prune distance is
    /// the exact minimum; a value equal to it only says no pair came closer.
    pub min_m: Option<f64>,
}

impl ClearanceViolations {
    /// Books one tick's clearance `c` (NaN: unknown) against `margin`.
    fn book(&mut self, c: f64, margin: f64) {
        if c.is_nan() || c < margin - TOLERANCE_M {
            self.count += 1;
            let shortfall = if c.is_nan() {
                f64::INFINITY
            } else {
                margin - c
            };
            if shortfall > self.worst_m {
                self.worst_m = shortfall;
            }
        }
        if !c.is_nan() {
            self.min_m = Some(match self.min_m {
                Some(m) if m <= c => m,
                _ => c,
            });
        }
    }

    /// Books a tick with a non-finite position.
    fn book_non_finite(&mut self) {
        self.count += 1;
        self.worst_m = f64::INFINITY;
    }
}

#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct ClearanceReport {
    /// Every link against every obstacle segment, against `margin_m` (d_safe).
    pub obstacles: ClearanceViolations,
    /// Every pair of links that share no joint, against `self_margin_m`.
    pub self_links: ClearanceViolations,
    pub margin_m: f64,
    pub self_margin_m: f64,
}

/// Slack on every box-gap test, m: a pair is skipped only when its boxes are
/// more than the bound + this apart, so rounding in the gaps (coordinates up
/// to ~1e6 m) can never skip a pair whose computed distance is below the bound.
const PRUNE_SLACK_M: f64 = 1e-9;

/// An axis-aligned box, its lower and upper corner.
#[derive(Debug, Clone, Copy, Default)]
struct Aabb {
    lo: [f64; 2],
    hi: [f64; 2],
}

impl Aabb {
    const EVERYWHERE: Self = Self {
        lo: [f64::NEG_INFINITY; 2],
        hi: [f64::INFINITY; 2],
    };

    fn of(a: Vector2<f64>, b: Vector2<f64>) -> Self {
        Self {
            lo: [a.x.min(b.x), a.y.min(b.y)],
            hi: [a.x.max(b.x), a.y.max(b.y)],
        }
    }

    fn union(&self, other: &Self) -> Self {
        Self {
            lo: [self.lo[0].min(other.lo[0]), self.lo[1].min(other.lo[1])],
            hi: [self.hi[0].max(other.hi[0]), self.hi[1].max(other.hi[1])],
        }
    }

    /// True when the boxes are more than `bound` + PRUNE_SLACK_M apart: then
    /// every point of one is farther than `bound` from every point of the
    /// other. Never true for an infinite box, nor when `bound` is ∞.
    fn apart(&self, other: &Self, bound: f64) -> bool {
        let b = bound + PRUNE_SLACK_M;
        let gx = (other.lo[0] - self.hi[0]).max(self.lo[0] - other.hi[0]);
        let gy = (other.lo[1] - self.hi[1]).max(self.lo[1] - other.hi[1]);
        if gx > b || gy > b {
            return true;
        }
        // Both gaps positive: the corners are the closest points.
        gx > 0.0 && gy > 0.0 && gx * gx + gy * gy > b * b
    }
}

/// An obstacle segment and its box.
#[derive(Debug, Clone, Copy)]
struct Segment {
    a: Vector2<f64>,
    b: Vector2<f64>,
    aabb: Aabb,
}

/// One link in the sweep: its box and its index.
#[derive(Debug, Clone, Copy, Default)]
struct SweepEntry {
    aabb: Aabb,
    link: usize,
}

/// Obstacle segments, or links, per chunk: boxes of chunks are tested before
/// those of their members.
const CHUNK: usize = 8;

/// Up to CHUNK consecutive segments of one polyline and their common box.
#[derive(Debug, Clone, Copy)]
struct Chunk {
    aabb: Aabb,
    start: usize,
    end: usize,
}

/// See the module documentation.
pub struct ClearanceMonitor {
    /// Obstacle segments; a one-point polyline is a zero-length segment.
    segments: Vec<Segment>,
    /// The segments in chunks, in order, covering all of them.
    chunks: Vec<Chunk>,
    margin_m: f64,
    self_margin_m: f64,
    /// max(self_margin_m, SELF_PRUNE_FLOOR_M).
    prune_m: f64,
    links: usize,
    /// Every link's box, sorted by the lower bound along the sweep axis before
    /// each sweep; kept between ticks, so the sort starts from nearly sorted
    /// input.
    sweep: Vec<SweepEntry>,
    /// Per CHUNK consecutive links, their common box (obstacle check).
    link_chunks: Vec<Aabb>,
    /// Closest (link, segment) of the last tick, measured first: its distance
    /// bounds the search from the start.
    last_obstacle_pair: Option<(usize, usize)>,
    /// Closest pair of links of the last tick, if below the prune distance.
    last_self_pair: Option<(usize, usize)>,
    last_obstacle: f64,
    last_self: f64,
    obstacles: ClearanceViolations,
    self_links: ClearanceViolations,
}

impl ClearanceMonitor {
    /// `obstacles`: polylines (consecutive points form segments; a polyline of
    /// one point is a point obstacle, a zero-length segment; an empty one is
    /// nothing). `links`: n. Allocates everything here, once.
    pub fn new(
        obstacles: &[Vec<Vector2<f64>>],
        margin_m: f64,
        self_margin_m: f64,
        links: usize,
    ) -> Self {
        let segment = |a: Vector2<f64>, b: Vector2<f64>| Segment {
            a,
            b,
            // A non-finite point has a box that is never apart from any, so
            // its NaN distance is always measured, never pruned.
            aabb: if a.iter().chain(b.iter()).all(|c| c.is_finite()) {
                Aabb::of(a, b)
            } else {
                Aabb::EVERYWHERE
            },
        };
        let mut segments = Vec::new();
        let mut chunks = Vec::new();
        for line in obstacles {
            let first = segments.len();
            match line.len() {
                0 => {}
                1 => segments.push(segment(line[0], line[0])),
                _ => segments.extend(line.windows(2).map(|w| segment(w[0], w[1]))),
            }
            for start in (first..segments.len()).step_by(CHUNK) {
                let end = (start + CHUNK).min(segments.len());
                let aabb = segments[start..end]
                    .iter()
                    .fold(segments[start].aabb, |u, s| u.union(&s.aabb));
                chunks.push(Chunk { aabb, start, end });
            }
        }
        Self {
            segments,
            chunks,
            margin_m,
            self_margin_m,
            prune_m: self_margin_m.max(SELF_PRUNE_FLOOR_M),
            links,
            sweep: (0..links)
                .map(|link| SweepEntry {
                    aabb: Aabb::default(),
                    link,
                })
                .collect(),
            link_chunks: vec![Aabb::default(); links.div_ceil(CHUNK)],
            last_obstacle_pair: None,
            last_self_pair: None,
            last_obstacle: f64::INFINITY,
            last_self: f64::INFINITY,
            obstacles: ClearanceViolations::default(),
            self_links: ClearanceViolations::default(),
        }
    }

    /// The prune distance of the self check, m: max(self_margin_m, SELF_PRUNE_FLOOR_M).
    pub fn self_prune_m(&self) -> f64 {
        self.prune_m
    }

    /// Judges one tick: `points` are the n + 1 joint positions (base first).
    /// Never allocates. Ignores (returns without booking, `last` unchanged) a
    /// slice whose length is not n + 1. A non-finite value is booked as a
    /// violation of both kinds (count += 1, worst_m = ∞) and `last` becomes
    /// (NaN, NaN).
    pub fn check(&mut self, points: &[Vector2<f64>]) {
        if points.len() != self.links + 1 {
            return;
        }
        if !points.iter().all(|p| p.x.is_finite() && p.y.is_finite()) {
            self.obstacles.book_non_finite();
            self.self_links.book_non_finite();
            self.last_obstacle = f64::NAN;
            self.last_self = f64::NAN;
            return;
        }

        self.last_obstacle = self.obstacle_clearance(points);
        if self.last_obstacle != f64::INFINITY {
            self.obstacles.book(self.last_obstacle, self.margin_m);
        }

        self.last_self = if self.links >= 3 {
            let c = self.self_clearance(points);
            self.self_links.book(c, self.self_margin_m);
            c
        } else {
            f64::INFINITY
        };
    }

    /// Clearances of the last check: (obstacle clearance, self clearance), ∞
    /// where nothing is checked. The self clearance is saturated at the prune
    /// distance (see [`ClearanceViolations::min_m`]).
    pub fn last(&self) -> (f64, f64) {
        (self.last_obstacle, self.last_self)
    }

    pub fn report(&self) -> ClearanceReport {
        ClearanceReport {
            obstacles: self.obstacles,
            self_links: self.self_links,
            margin_m: self.margin_m,
            self_margin_m: self.self_margin_m,
        }
    }

    /// Exact minimum over every link and every obstacle segment; ∞ when there
    /// is none, NaN when some distance is NaN (a non-finite obstacle).
    ///
    /// Every (link, segment) is considered; the distance is computed unless
    /// the boxes alone (of the link or its chunk of CHUNK consecutive links,
    /// of the segment or its chunk of CHUNK consecutive segments) prove it above
    /// the smallest distance found so far, which starts at the last tick's
    /// closest pair. Skipping those cannot change the minimum. A segment with a
    /// non-finite point has a box that is never apart from any: it is always
    /// measured, and a NaN distance is returned, booked as a violation.
    fn obstacle_clearance(&mut self, points: &[Vector2<f64>]) -> f64 {
        if self.segments.is_empty() || self.links == 0 {
            return f64::INFINITY;
        }
        let mut min = f64::INFINITY;
        let mut best = None;
        if let Some((i, s)) = self.last_obstacle_pair {
            let seg = &self.segments[s];
            min = segment_distance(points[i], points[i + 1], seg.a, seg.b);
            best = Some((i, s));
        }
        if min == 0.0 || min.is_nan() {
            self.last_obstacle_pair = best;
            return min;
        }
        for (c, chunk) in self.link_chunks.iter_mut().enumerate() {
            let (start, end) = (c * CHUNK, ((c + 1) * CHUNK).min(self.links));
            *chunk = (start..end).fold(Aabb::of(points[start], points[start]), |u, i| {
                u.union(&Aabb::of(points[i], points[i + 1]))
            });
        }
        'all: for (c, link_chunk) in self.link_chunks.iter().enumerate() {
            for chunk in &self.chunks {
                if link_chunk.apart(&chunk.aabb, min) {
                    continue;
                }
                for i in c * CHUNK..((c + 1) * CHUNK).min(self.links) {
                    let (p, q) = (points[i], points[i + 1]);
                    let aabb = Aabb::of(p, q);
                    if aabb.apart(&chunk.aabb, min) {
                        continue;
                    }
                    for s in chunk.start..chunk.end {
                        let seg = &self.segments[s];
                        if aabb.apart(&seg.aabb, min) {
                            continue;
                        }
                        let d = segment_distance(p, q, seg.a, seg.b);
                        if d < min || d.is_nan() {
                            min = d;
                            best = Some((i, s));
                            if d == 0.0 || d.is_nan() {
                                break 'all;
                            }
                        }
                    }
                }
            }
        }
        self.last_obstacle_pair = best;
        min
    }

    /// min(exact minimum over link pairs sharing no joint, prune distance), by
    /// sweep-and-prune. Needs n ≥ 3 and finite points.
    ///
    /// The bound starts at the prune distance, or at the distance of the last
    /// tick's closest pair when that is smaller, and shrinks to the smallest
    /// distance found. The links are sorted by their boxes' lower bound along
    /// the axis where they overlap least; each link is paired only with the
    /// links after it whose boxes start within the bound of its end along that
    /// axis, and measured only when the two boxes are within the bound of each
    /// other. A pair is therefore skipped only when its boxes, hence the
    /// links, are provably farther apart than the bound: no pair closer than
    /// the prune distance is ever missed, and the result is exact whenever it
    /// is below the prune distance.
    fn self_clearance(&mut self, points: &[Vector2<f64>]) -> f64 {
        let n = self.links;
        let (mut cmin, mut cmax) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let mut extent = [0.0; 2];
        for e in self.sweep.iter_mut() {
            e.aabb = Aabb::of(points[e.link], points[e.link + 1]);
            for k in 0..2 {
                let c = 0.5 * (e.aabb.lo[k] + e.aabb.hi[k]);
                cmin[k] = cmin[k].min(c);
                cmax[k] = cmax[k].max(c);
                extent[k] += e.aabb.hi[k] - e.aabb.lo[k];
            }
        }

        let mut min = self.prune_m;
        let mut best = None;
        if let Some((i, j)) = self.last_self_pair {
            let d = segment_distance(points[i], points[i + 1], points[j], points[j + 1]);
            if d < min || d.is_nan() {
                min = d;
                best = Some((i, j));
            }
        }

        if min > 0.0 {
            // Sweep along the axis on which a link's interval, widened by
            // the bound, covers the smallest share of the spread of all
            // links: (mean extent + bound) / spread, compared without
            // dividing. A straight arm along either axis then costs O(n)
            // pairs, not O(n²).
            let share = |k: usize| (extent[k] / n as f64 + min) * (cmax[1 - k] - cmin[1 - k]);
            let ax = if share(0) <= share(1) { 0 } else { 1 };
            self.sweep
                .sort_unstable_by(|e, f| e.aabb.lo[ax].total_cmp(&f.aabb.lo[ax]));
            'sweep: for a in 0..n {
                let ei = self.sweep[a];
                for ej in &self.sweep[a + 1..] {
                    // Sorted by lo[ax]: every later box starts farther still.
                    if ej.aabb.lo[ax] - ei.aabb.hi[ax] > min + PRUNE_SLACK_M {
                        break;
                    }
                    let (i, j) = (ei.link, ej.link);
                    if i.abs_diff(j) < 2 || ei.aabb.apart(&ej.aabb, min) {
                        continue;
                    }
                    let d = segment_distance(points[i], points[i + 1], points[j], points[j + 1]);
                    if d < min || d.is_nan() {
                        min = d;
                        best = Some((i.min(j), i.max(j)));
                        if d == 0.0 || d.is_nan() {
                            break 'sweep;
                        }
                    }
                }
            }
        }
        self.last_self_pair = best;
        min
    }
}

/// The smaller of `a` and `b`, NaN if either is.
fn min_nan(a: f64, b: f64) -> f64 {
    if a < b || a.is_nan() {
        a
    } else {
        b
    }
}

fn cross(u: Vector2<f64>, v: Vector2<f64>) -> f64 {
    u.x * v.y - u.y * v.x
}

/// Exact distance from `p` to segment [a, b] (a point when a = b).
fn point_segment_distance(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    let d = b - a;
    let w = p - a;
    let dd = d.dot(&d);
    if dd <= 0.0 {
        return w.norm();
    }
    let t = w.dot(&d) / dd;
    if t <= 0.0 {
        w.norm()
    } else if t >= 1.0 {
        (p - b).norm()
    } else {
        (w - d * t).norm()
    }
}

/// Exact distance between segments [a0, a1] and [b0, b1] in the plane: 0 when
/// they cross or touch (collinear overlap and zero-length segments included).
///
/// Two segments that do not cross have their closest pair at an endpoint of
/// one of them, so the distance is the least of the four endpoint–segment
/// distances. Only a proper crossing (each segment's endpoints strictly on
/// both sides of the other's line) needs its own test; touching and collinear
/// overlap put an endpoint on the other segment, where its distance is 0 (up
/// to rounding). Parallel and zero-length segments need no special case.
fn segment_distance(a0: Vector2<f64>, a1: Vector2<f64>, b0: Vector2<f64>, b1: Vector2<f64>) -> f64 {
    let da = a1 - a0;
    let db = b1 - b0;
    let o1 = cross(da, b0 - a0);
    let o2 = cross(da, b1 - a0);
    let o3 = cross(db, a0 - b0);
    let o4 = cross(db, a1 - b0);
    let opposite = |p: f64, q: f64| (p > 0.0 && q < 0.0) || (p < 0.0 && q > 0.0);
    if opposite(o1, o2) && opposite(o3, o4) {
        return 0.0;
    }
    let d = min_nan(
        point_segment_distance(a0, b0, b1),
        point_segment_distance(a1, b0, b1),
    );
    let d = min_nan(d, point_segment_distance(b0, a0, a1));
    min_nan(d, point_segment_distance(b1, a0, a1))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// xorshift64*, seeded.
    struct Rng(u64);

    impl Rng {
        fn new(seed: u64) -> Self {
            Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
        }
        fn next_u64(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
        }
        /// Uniform in [0, 1).
        fn unit(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.unit()
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next_u64() % n
        }
        fn point(&mut self, r: f64) -> Vector2<f64> {
            Vector2::new(self.range(-r, r), self.range(-r, r))
        }
        fn dir(&mut self) -> Vector2<f64> {
            let t = self.range(-std::f64::consts::PI, std::f64::consts::PI);
            Vector2::new(t.cos(), t.sin())
        }
    }

    fn v(x: f64, y: f64) -> Vector2<f64> {
        Vector2::new(x, y)
    }

    /// Minimum of |p(s) − q(t)| over a dense grid of (s, t): never below the
    /// true distance, and above it by at most (|A| + |B|) / (2·(N − 1)).
    fn sampled_distance(
        a0: Vector2<f64>,
        a1: Vector2<f64>,
        b0: Vector2<f64>,
        b1: Vector2<f64>,
    ) -> f64 {
        const N: usize = 2001;
        let step = 1.0 / (N - 1) as f64;
        let mut best = f64::INFINITY;
        for i in 0..N {
            let p = a0 + (a1 - a0) * (i as f64 * step);
            for j in 0..N {
                let q = b0 + (b1 - b0) * (j as f64 * step);
                let d = p - q;
                best = best.min(d.x * d.x + d.y * d.y);
            }
        }
        best.sqrt()
    }

    /// A random pair of segments of length ≤ 1, of a random kind.
    fn random_pair(rng: &mut Rng) -> [Vector2<f64>; 4] {
        let a0 = rng.point(1.0);
        let a1 = a0 + rng.dir() * rng.range(0.0, 1.0);
        let da = a1 - a0;
        let len_b = rng.range(0.0, 1.0);
        match rng.below(9) {
            // General position.
            0 => {
                let b0 = rng.point(1.0);
                [a0, a1, b0, b0 + rng.dir() * len_b]
            }
            // Parallel, offset sideways and along.
            1 => {
                let u = da.try_normalize(0.0).unwrap_or(v(1.0, 0.0));
                let nrm = v(-u.y, u.x);
                let b0 = a0 + u * rng.range(-1.5, 1.5) + nrm * rng.range(-0.5, 0.5);
                let s = if rng.below(2) == 0 { 1.0 } else { -1.0 };
                [a0, a1, b0, b0 + u * (s * len_b)]
            }
            // Collinear, overlapping or disjoint.
            2 => {
                let b0 = a0 + da * rng.range(-1.5, 2.5);
                [a0, a1, b0, b0 + da * rng.range(-1.0, 1.0)]
            }
            // Crossing: both pass through a common interior point.
            3 => {
                let x = a0 + da * rng.range(0.05, 0.95);
                let d = rng.dir() * len_b;
                let t = rng.range(0.05, 0.95);
                [a0, a1, x - d * t, x + d * (1.0 - t)]
            }
            // Touching: an endpoint of B on A.
            4 => {
                let x = a0 + da * rng.unit();
                [a0, a1, x, x + rng.dir() * len_b]
            }
            // Touching end to end.
            5 => [a0, a1, a1, a1 + rng.dir() * len_b],
            // A zero-length B.
            6 => {
                let b0 = rng.point(1.0);
                [a0, a1, b0, b0]
            }
            // Both zero-length.
            7 => {
                let b0 = rng.point(1.0);
                [a0, a0, b0, b0]
            }
            // Nearly parallel.
            _ => {
                let t = rng.range(-1e-6, 1e-6);
                let u = da.try_normalize(0.0).unwrap_or(v(1.0, 0.0));
                let r = v(u.x * t.cos() - u.y * t.sin(), u.x * t.sin() + u.y * t.cos());
                let b0 = a0 + rng.point(0.3);
                [a0, a1, b0, b0 + r * len_b]
            }
        }
    }

    #[test]
    fn segment_distance_matches_dense_sampling() {
        let mut rng = Rng::new(0x5eed_0001);
        for case in 0..450 {
            let [a0, a1, b0, b1] = random_pair(&mut rng);
            let reference = sampled_distance(a0, a1, b0, b1);
            for (p0, p1, q0, q1) in [(a0, a1, b0, b1), (b1, b0, a0, a1), (a1, a0, b1, b0)] {
                let d = segment_distance(p0, p1, q0, q1);
                assert!(
                    d <= reference + 1e-12 && d >= reference - 1e-3 && d >= 0.0,
                    "case {case}: {d} vs sampled {reference} for {a0:?} {a1:?} {b0:?} {b1:?}"
                );
            }
        }
    }

    #[test]
    fn segment_distance_exact_cases() {
        // Crossing.
        assert_eq!(
            segment_distance(v(-1.0, 0.0), v(1.0, 0.0), v(0.0, -1.0), v(0.0, 1.0)),
            0.0
        );
        // T touching, end to end touching.
        assert_eq!(
            segment_distance(v(-1.0, 0.0), v(1.0, 0.0), v(0.5, 0.0), v(0.5, 2.0)),
            0.0
        );
        assert_eq!(
            segment_distance(v(-1.0, 0.0), v(1.0, 0.0), v(1.0, 0.0), v(3.0, 2.0)),
            0.0
        );
        // Collinear: overlap, containment, gap.
        assert_eq!(
            segment_distance(v(0.0, 0.0), v(2.0, 0.0), v(1.0, 0.0), v(3.0, 0.0)),
            0.0
        );
        assert_eq!(
            segment_distance(v(0.0, 0.0), v(4.0, 0.0), v(1.0, 0.0), v(2.0, 0.0)),
            0.0
        );
        assert_eq!(
            segment_distance(v(0.0, 0.0), v(1.0, 0.0), v(3.0, 0.0), v(2.0, 0.0)),
            1.0
        );
        // Parallel: overlapping and shifted.
        assert_eq!(
            segment_distance(v(0.0, 0.0), v(2.0, 0.0), v(1.0, 0.5), v(3.0, 0.5)),
            0.5
        );
        assert_eq!(
            segment_distance(v(0.0, 0.0), v(1.0, 0.0), v(4.0, 4.0), v(5.0, 4.0)),
            5.0
        );
        // Zero-length: on, beside, and both.
        assert_eq!(
            segment_distance(v(0.0, 0.0), v(2.0, 0.0), v(1.0, 0.0), v(1.0, 0.0)),
            0.0
        );
        assert_eq!(
            segment_distance(v(0.0, 0.0), v(2.0, 0.0), v(1.0, 0.25), v(1.0, 0.25)),
            0.25
        );
        assert_eq!(
            segment_distance(v(0.0, 0.0), v(0.0, 0.0), v(3.0, 4.0), v(3.0, 4.0)),
            5.0
        );
        assert_eq!(
            segment_distance(v(1.0, 1.0), v(1.0, 1.0), v(1.0, 1.0), v(1.0, 1.0)),
            0.0
        );
        // Identical and reversed.
        assert_eq!(
            segment_distance(v(0.0, 0.0), v(1.0, 1.0), v(1.0, 1.0), v(0.0, 0.0)),
            0.0
        );
    }

    fn random_arm(rng: &mut Rng, n: usize, len: f64) -> Vec<Vector2<f64>> {
        let mut pts = Vec::with_capacity(n + 1);
        let mut p = v(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
        let mut theta = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
        pts.push(p);
        for _ in 0..n {
            theta += rng.range(-3.0, 3.0);
            p += v(theta.cos(), theta.sin()) * len;
            pts.push(p);
        }
        pts
    }

    fn brute_self_min(points: &[Vector2<f64>]) -> f64 {
        let n = points.len() - 1;
        let mut min = f64::INFINITY;
        for i in 0..n {
            for j in i + 2..n {
                let d = segment_distance(points[i], points[i + 1], points[j], points[j + 1]);
                min = min.min(d);
            }
        }
        min
    }

    #[test]
    fn sweep_and_prune_equals_brute_force() {
        let mut rng = Rng::new(0x5eed_0002);
        let mut below_prune = 0;
        let mut pts = Vec::new();
        for &n in &[3usize, 4, 7, 30, 200] {
            for &len in &[1.0, 0.05] {
                for &self_margin in &[0.0, 0.05, 0.3 * len, 2.0 * len] {
                    let mut mon = ClearanceMonitor::new(&[], 0.1, self_margin, n);
                    let prune = mon.self_prune_m();
                    assert_eq!(prune, self_margin.max(SELF_PRUNE_FLOOR_M));
                    let mut expected = ClearanceViolations::default();
                    for tick in 0..80 {
                        // Every other tick moves the last arm a little, so the
                        // closest pair of the last tick seeds the search.
                        pts = if tick % 2 == 0 {
                            random_arm(&mut rng, n, len)
                        } else {
                            pts.iter().map(|p| p + rng.point(0.01 * len)).collect()
                        };
                        mon.check(&pts);
                        let brute = brute_self_min(&pts);
                        let (obs, got) = mon.last();
                        assert_eq!(obs, f64::INFINITY);
                        assert_eq!(
                            got,
                            brute.min(prune),
                            "n {n} len {len} margin {self_margin}"
                        );
                        if brute < prune {
                            below_prune += 1;
                        }
                        expected.book(brute.min(prune), self_margin);
                    }
                    let report = mon.report();
                    assert_eq!(report.self_links, expected);
                    assert_eq!(report.obstacles, ClearanceViolations::default());
                }
            }
        }
        // The comparison must have been exercised below the prune distance.
        assert!(below_prune > 800, "{below_prune}");
    }

    #[test]
    fn straight_and_folded_arms() {
        // Straight arms along either axis: no pair within the prune distance.
        for dir in [v(1.0, 0.0), v(0.0, 1.0), v(0.6, -0.8)] {
            let n = 1024;
            let pts: Vec<_> = (0..=n).map(|i| dir * (0.1 * i as f64)).collect();
            let mut mon = ClearanceMonitor::new(&[], 0.05, 0.02, n);
            mon.check(&pts);
            assert_eq!(mon.last().1, SELF_PRUNE_FLOOR_M);
            assert_eq!(mon.report().self_links.count, 0);
        }
        // A hairpin: links 0 and 2 are 0.01 apart.
        let pts = [v(0.0, 0.0), v(1.0, 0.0), v(1.0, 0.01), v(0.0, 0.01)];
        let mut mon = ClearanceMonitor::new(&[], 0.05, 0.02, 3);
        mon.check(&pts);
        mon.check(&pts);
        let r = mon.report().self_links;
        assert_eq!(r.count, 2);
        assert!((r.worst_m - 0.01).abs() < 1e-12, "{r:?}");
        assert!((r.min_m.unwrap() - 0.01).abs() < 1e-12, "{r:?}");
        // Crossing links: clearance 0.
        let pts = [v(0.0, 0.0), v(1.0, 0.0), v(0.5, 0.5), v(0.5, -0.5)];
        mon.check(&pts);
        assert_eq!(mon.last().1, 0.0);
        assert_eq!(mon.report().self_links.worst_m, 0.02);
    }

    #[test]
    fn obstacle_margin_counts() {
        let wall = vec![vec![v(-2.0, 0.0), v(2.0, 0.0)]];
        let mut mon = ClearanceMonitor::new(&wall, 0.05, 0.02, 2);
        // Both links 0.03 from the wall: one count for the tick.
        mon.check(&[v(-1.0, 0.03), v(0.0, 0.03), v(1.0, 0.03)]);
        let r = mon.report();
        assert_eq!(r.obstacles.count, 1);
        assert!((r.obstacles.worst_m - 0.02).abs() < 1e-12, "{r:?}");
        assert!((r.obstacles.min_m.unwrap() - 0.03).abs() < 1e-12);
        // n < 3: no self pairs.
        assert_eq!(r.self_links, ClearanceViolations::default());
        assert_eq!(mon.last().1, f64::INFINITY);
        assert_eq!(r.margin_m, 0.05);
        assert_eq!(r.self_margin_m, 0.02);

        // At 0.06: not counted.
        mon.check(&[v(-1.0, 0.06), v(0.0, 0.06), v(1.0, 0.06)]);
        let r = mon.report();
        assert_eq!(r.obstacles.count, 1);
        assert!((mon.last().0 - 0.06).abs() < 1e-12);
        assert!((r.obstacles.min_m.unwrap() - 0.03).abs() < 1e-12);

        // Within the tolerance: not counted.
        mon.check(&[v(-1.0, 0.05 - 0.5e-6), v(0.0, 0.06), v(1.0, 0.06)]);
        assert_eq!(mon.report().obstacles.count, 1);

        // Wrong length: ignored.
        let (before, last_before) = (mon.report(), mon.last());
        mon.check(&[v(0.0, 0.0), v(1.0, 0.0)]);
        mon.check(&[v(0.0, 0.0), v(f64::NAN, 0.0)]);
        assert_eq!(mon.report(), before);
        assert_eq!(mon.last(), last_before);

        // NaN: counted as both kinds, worst ∞.
        mon.check(&[v(-1.0, 0.5), v(f64::NAN, 0.5), v(1.0, 0.5)]);
        let r = mon.report();
        assert_eq!(r.obstacles.count, 2);
        assert_eq!(r.obstacles.worst_m, f64::INFINITY);
        assert_eq!(r.self_links.count, 1);
        assert_eq!(r.self_links.worst_m, f64::INFINITY);
        assert!(mon.last().0.is_nan() && mon.last().1.is_nan());

        // Infinity too, and with n ≥ 3.
        let mut mon = ClearanceMonitor::new(&wall, 0.05, 0.02, 3);
        mon.check(&[v(0.0, 1.0), v(1.0, 1.0), v(f64::INFINITY, 1.0), v(2.0, 1.0)]);
        assert_eq!(mon.report().obstacles.count, 1);
        assert_eq!(mon.report().self_links.count, 1);
    }

    #[test]
    fn obstacle_polylines_points_and_no_obstacles() {
        let obstacles = vec![
            vec![],
            vec![v(0.5, 0.2)],
            vec![v(3.0, -1.0), v(3.0, 1.0), v(4.0, 1.0)],
        ];
        let mut mon = ClearanceMonitor::new(&obstacles, 0.05, 0.02, 1);
        mon.check(&[v(0.0, 0.0), v(1.0, 0.0)]);
        assert!((mon.last().0 - 0.2).abs() < 1e-15);
        mon.check(&[v(2.0, 0.0), v(2.99, 0.0)]);
        assert!((mon.last().0 - 0.01).abs() < 1e-12);
        mon.check(&[v(2.0, 0.0), v(3.5, 0.0)]);
        assert_eq!(mon.last().0, 0.0);
        let r = mon.report().obstacles;
        assert_eq!(r.count, 2);
        assert_eq!(r.worst_m, 0.05);
        assert_eq!(r.min_m, Some(0.0));

        // A non-finite obstacle point is never pruned away: booked every tick.
        let bad = vec![
            vec![v(10.0, 10.0), v(11.0, 10.0)],
            vec![v(50.0, 50.0), v(f64::NAN, 50.0)],
        ];
        let mut mon = ClearanceMonitor::new(&bad, 0.05, 0.02, 1);
        mon.check(&[v(0.0, 0.0), v(1.0, 0.0)]);
        mon.check(&[v(0.0, 0.0), v(1.0, 0.0)]);
        assert!(mon.last().0.is_nan());
        let r = mon.report().obstacles;
        assert_eq!((r.count, r.worst_m, r.min_m), (2, f64::INFINITY, None));

        // No obstacles: nothing to check.
        let mut mon = ClearanceMonitor::new(&[vec![]], 0.05, 0.02, 2);
        mon.check(&[v(0.0, 0.0), v(1.0, 0.0), v(2.0, 0.0)]);
        assert_eq!(mon.last(), (f64::INFINITY, f64::INFINITY));
        assert_eq!(mon.report().obstacles, ClearanceViolations::default());
    }

    #[test]
    fn obstacles_match_brute_force_on_random_arms() {
        let mut rng = Rng::new(0x5eed_0003);
        for &(n, lines, len) in &[(1usize, 3usize, 1.0), (30, 6, 0.2), (203, 9, 0.05)] {
            // Polylines of 1 to 40 points, as random walks (chunks of nearby
            // segments) or scattered points (chunks with large boxes).
            let obstacles: Vec<Vec<Vector2<f64>>> = (0..lines)
                .map(|k| {
                    let m = 1 + (k * 13) % 40;
                    let mut p = rng.point(4.0);
                    (0..m)
                        .map(|_| {
                            p = if k % 2 == 0 {
                                p + rng.point(0.3)
                            } else {
                                rng.point(4.0)
                            };
                            p
                        })
                        .collect()
                })
                .collect();
            let segs: Vec<_> = obstacles
                .iter()
                .flat_map(|l| {
                    if l.len() == 1 {
                        vec![(l[0], l[0])]
                    } else {
                        l.windows(2).map(|w| (w[0], w[1])).collect()
                    }
                })
                .collect();
            let mut mon = ClearanceMonitor::new(&obstacles, 0.05, 0.02, n);
            let mut pts = Vec::new();
            for tick in 0..100 {
                pts = if tick % 2 == 0 {
                    random_arm(&mut rng, n, len)
                } else {
                    pts.iter().map(|p| p + rng.point(0.01)).collect()
                };
                mon.check(&pts);
                let mut brute = f64::INFINITY;
                for w in pts.windows(2) {
                    for &(s0, s1) in &segs {
                        brute = brute.min(segment_distance(w[0], w[1], s0, s1));
                    }
                }
                assert_eq!(mon.last().0, brute, "n {n} tick {tick}");
            }
        }
    }
}
