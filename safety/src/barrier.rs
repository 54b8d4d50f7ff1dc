//! Barrier rows from geometry, the QP's steer away from obstacles and from
//! the arm itself: `nᵀ·J_c·q̇ ≥ −min(γ·(d − d_m), s_stop(d − d_m))` (a
//! control-barrier function; s_stop is the approach speed a row could still
//! brake from, see `SafetyFilter::approach_cap`), c the point of a link
//! nearest the feature, n the unit normal from the feature to c, J_c that
//! point's 2×n Jacobian and d_m the margin (d_safe, or the self margin).
//!
//! One candidate per (link, obstacle segment) and per pair of links that share
//! no joint, within the activation distance; the K nearest become rows. At
//! and through contact (d = 0) a pair keeps the last normal it had, and its
//! distance is signed along it, so a link never loses its row where it
//! matters most. The rows shape the command; the guarantee is the
//! certificate ([`crate::certify`]) every command must pass after them.

use config::SafetyConfig;
use kinematics::collision::closest_points;
use kinematics::Arm;
use nalgebra::Vector2;

use crate::filter::SafetyFilter;

/// The rows aim this share beyond each margin: the certificate checks the
/// margin itself, so an answer that meets the rows has room for the
/// joint-wise brake's curve before the certificate would refuse it.
pub const ROW_BUFFER: f64 = 0.25;

/// The feature a row keeps a link from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Feature {
    /// Obstacle segment s (index into the flattened segments).
    Segment,
    /// Link `other` (0-based) at `fraction` along it.
    Link { other: usize, fraction: f64 },
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    /// Signed distance minus the margin it must keep.
    room: f64,
    normal: Vector2<f64>,
    /// 0-based link and the fraction along it of its nearest point.
    link: usize,
    fraction: f64,
    feature: Feature,
}

/// Buffers for the rows, sized once.
pub struct Barriers {
    arm: Arm,
    rate: f64,
    clearance: f64,
    self_clearance: f64,
    activation: f64,
    segments: Vec<[Vector2<f64>; 2]>,
    /// The last normal of each (link, segment), n × S; zero: none yet.
    last_normal: Vec<Vector2<f64>>,
    points: Vec<Vector2<f64>>,
    /// The K nearest candidates, by room.
    nearest: Vec<Candidate>,
    coeffs: Vec<f64>,
    other: Vec<f64>,
}

impl Barriers {
    pub fn new(arm: &Arm, config: &SafetyConfig, obstacles: &[Vec<Vector2<f64>>]) -> Self {
        let segments = kinematics::collision::segments_of(obstacles);
        let n = arm.links();
        Self {
            arm: *arm,
            rate: config.barrier_rate,
            clearance: config.clearance_m * (1.0 + ROW_BUFFER),
            self_clearance: config.self_clearance_m * (1.0 + ROW_BUFFER),
            activation: config.activation_m,
            last_normal: vec![Vector2::zeros(); n * segments.len()],
            segments,
            points: Vec::with_capacity(n + 1),
            nearest: Vec::with_capacity(config.barrier_rows + 1),
            coeffs: vec![0.0; n],
            other: vec![0.0; n],
        }
    }

    /// Rows this geometry can ever need (0: no obstacle and too few links to fold).
    pub fn needs_rows(arm: &Arm, obstacles: &[Vec<Vector2<f64>>]) -> bool {
        !obstacles.is_empty() || arm.links() >= 3
    }

    fn offer(&mut self, k: usize, c: Candidate) {
        let at = self.nearest.partition_point(|x| x.room <= c.room);
        if at < k {
            if self.nearest.len() == k {
                self.nearest.pop();
            }
            self.nearest.insert(at, c);
        }
    }

    /// Sets the filter's barrier rows for joints `q` (clears them first).
    pub fn fill(&mut self, q: &[f64], filter: &mut SafetyFilter) {
        filter.clear_barriers();
        let k = filter.barrier_capacity();
        if k == 0 {
            return;
        }
        self.arm.joint_positions_into(q, &mut self.points);
        self.nearest.clear();
        let n = self.arm.links();
        let segs = self.segments.len();
        for j in 0..n {
            let (a0, a1) = (self.points[j], self.points[j + 1]);
            for s in 0..segs {
                let [b0, b1] = self.segments[s];
                let (d, fraction, on_obstacle) = closest_points(a0, a1, b0, b1);
                if d >= self.activation {
                    continue;
                }
                let p = a0 + (a1 - a0) * fraction;
                let kept = &mut self.last_normal[j * segs + s];
                let (signed, normal) = if d > 1e-12 {
                    *kept = (p - on_obstacle) / d;
                    (d, *kept)
                } else {
                    // Touching or crossing: the last normal, the distance signed
                    // along it (the deepest link end behind the segment).
                    let normal = if kept.norm_squared() > 0.0 {
                        *kept
                    } else {
                        segment_normal(b0, b1, (a0 + a1) * 0.5)
                    };
                    let depth = normal
                        .dot(&(a0 - on_obstacle))
                        .min(normal.dot(&(a1 - on_obstacle)))
                        .min(0.0);
                    (depth, normal)
                };
                self.offer(
                    k,
                    Candidate {
                        room: signed - self.clearance,
                        normal,
                        link: j,
                        fraction,
                        feature: Feature::Segment,
                    },
                );
            }
        }
        self.offer_link_pairs(k);
        for row in 0..self.nearest.len() {
            let c = self.nearest[row];
            row_from_points(
                &self.points,
                c.link + 1,
                c.fraction,
                c.normal,
                &mut self.coeffs,
            );
            if let Feature::Link { other, fraction } = c.feature {
                row_from_points(&self.points, other + 1, fraction, c.normal, &mut self.other);
                for (a, b) in self.coeffs.iter_mut().zip(&self.other) {
                    *a -= b;
                }
            }
            // Outside the margin the approach speed is capped by γ·room and by
            // the speed the row could still brake from; inside, the row pushes
            // out at γ·(margin − d), as far as this cycle's box allows.
            let lower = if c.room > 0.0 {
                -(self.rate * c.room).min(filter.approach_cap(&self.coeffs, c.room))
            } else {
                -self.rate * c.room
            };
            filter.set_barrier(row, &self.coeffs, lower);
        }
    }

    /// The links barrier row `row` of the last [`Barriers::fill`] keeps
    /// apart from its feature: the link, and the other link of a self pair
    /// (0-based); `None` for a row not filled.
    pub fn row_links(&self, row: usize) -> Option<(usize, Option<usize>)> {
        let c = self.nearest.get(row)?;
        let other = match c.feature {
            Feature::Segment => None,
            Feature::Link { other, .. } => Some(other),
        };
        Some((c.link, other))
    }

    /// Pairs of links that share no joint, within the activation distance.
    /// Link midpoints move at most l apart from one link to the next, so a
    /// far link lets the scan skip the ones that cannot be nearer.
    fn offer_link_pairs(&mut self, k: usize) {
        let n = self.arm.links();
        let l = self.arm.link_length();
        for i in 0..n {
            let (a0, a1) = (self.points[i], self.points[i + 1]);
            let (mid_a, half_a) = ((a0 + a1) * 0.5, (a1 - a0).norm() * 0.5);
            let mut j = i + 2;
            while j < n {
                let (b0, b1) = (self.points[j], self.points[j + 1]);
                let lower = ((b0 + b1) * 0.5 - mid_a).norm() - half_a - 0.5 * l;
                if lower >= self.activation {
                    j += 1 + ((lower - self.activation) / l) as usize;
                    continue;
                }
                let (d, fraction, on_b) = closest_points(a0, a1, b0, b1);
                if d < self.activation {
                    let p = a0 + (a1 - a0) * fraction;
                    let normal = if d > 1e-12 {
                        (p - on_b) / d
                    } else {
                        let m = mid_a - (b0 + b1) * 0.5;
                        m / m.norm().max(1e-12)
                    };
                    let ab = b1 - b0;
                    let fraction_b = if ab.norm_squared() > 0.0 {
                        ((on_b - b0).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    self.offer(
                        k,
                        Candidate {
                            room: d - self.self_clearance,
                            normal,
                            link: i,
                            fraction,
                            feature: Feature::Link {
                                other: j,
                                fraction: fraction_b,
                            },
                        },
                    );
                }
                j += 1;
            }
        }
    }
}

/// The unit normal of segment b0–b1 on the side of `toward` (a point
/// obstacle: from it toward `toward`).
fn segment_normal(b0: Vector2<f64>, b1: Vector2<f64>, toward: Vector2<f64>) -> Vector2<f64> {
    let t = b1 - b0;
    let n = if t.norm_squared() > 0.0 {
        Vector2::new(-t.y, t.x) / t.norm()
    } else {
        let v = toward - b0;
        if v.norm_squared() > 0.0 {
            v / v.norm()
        } else {
            Vector2::new(1.0, 0.0)
        }
    };
    if n.dot(&(toward - b0)) < 0.0 {
        -n
    } else {
        n
    }
}

/// `out = nᵀ·∂c/∂θ` for the point c at `fraction` s along link `j` (1-based).
///
/// c = p_{j−1} + s·(p_j − p_{j−1}), so ∂c/∂θ_i = Σ_{m=i}^{j−1} w_m·l·(−sin ψ_m, cos ψ_m)
/// with w = s for the link itself and 1 before it: the absolute angles ψ_m
/// first, then weighted suffix sums from the link down to the base.
pub fn link_point_row(
    q: &[f64],
    link_length: f64,
    j: usize,
    fraction: f64,
    normal: Vector2<f64>,
    out: &mut [f64],
) {
    out.fill(0.0);
    let j = j.min(q.len()).min(out.len());
    let mut psi = 0.0;
    for (m, &t) in q.iter().take(j).enumerate() {
        psi += t;
        out[m] = psi;
    }
    let mut acc = Vector2::zeros();
    for m in (0..j).rev() {
        let (s, c) = out[m].sin_cos();
        let weight = if m + 1 == j { fraction } else { 1.0 };
        acc += weight * link_length * Vector2::new(-s, c);
        out[m] = normal.dot(&acc);
    }
}

/// [`link_point_row`] from the joint positions p_0..p_n of the same joints:
/// link m's vector p_{m+1} − p_m is l·(cos ψ_m, sin ψ_m), so the row needs
/// no trigonometry (the fill already has the positions).
fn row_from_points(
    points: &[Vector2<f64>],
    j: usize,
    fraction: f64,
    normal: Vector2<f64>,
    out: &mut [f64],
) {
    out.fill(0.0);
    let j = j.min(points.len().saturating_sub(1)).min(out.len());
    let mut acc = Vector2::zeros();
    for m in (0..j).rev() {
        let link = points[m + 1] - points[m];
        let weight = if m + 1 == j { fraction } else { 1.0 };
        acc += weight * Vector2::new(-link.y, link.x);
        out[m] = normal.dot(&acc);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fill's rows, from the joint positions, equal the rows from the
    /// joints to rounding.
    #[test]
    fn rows_from_points_equal_rows_from_joints() {
        let arm = Arm::new(7, 0.4).unwrap();
        let q = [0.3, -0.5, 0.8, 0.2, -1.1, 2.0, -0.7];
        let mut points = Vec::new();
        arm.joint_positions_into(&q, &mut points);
        let normal = Vector2::new(-0.28, 0.96);
        for j in 1..=7 {
            for s in [0.0, 0.6, 1.0] {
                let (mut a, mut b) = ([0.0; 7], [0.0; 7]);
                link_point_row(&q, 0.4, j, s, normal, &mut a);
                row_from_points(&points, j, s, normal, &mut b);
                for i in 0..7 {
                    assert!(
                        (a[i] - b[i]).abs() < 1e-14,
                        "link {j} at {s}, joint {i}: {} vs {}",
                        a[i],
                        b[i]
                    );
                }
            }
        }
    }

    /// The row equals the finite-difference derivative of n·c(θ).
    #[test]
    fn row_is_the_jacobian_of_the_link_point() {
        let arm = Arm::new(5, 0.7).unwrap();
        let q = [0.3, -0.5, 0.8, 0.2, -1.1];
        let normal = Vector2::new(0.6, -0.8);
        let mut points = Vec::new();
        let point = |q: &[f64], j: usize, s: f64, points: &mut Vec<Vector2<f64>>| {
            arm.joint_positions_into(q, points);
            points[j - 1] + (points[j] - points[j - 1]) * s
        };
        for j in 1..=5 {
            for s in [0.0, 0.35, 1.0] {
                let mut row = [0.0; 5];
                link_point_row(&q, 0.7, j, s, normal, &mut row);
                for i in 0..5 {
                    let h = 1e-6;
                    let (mut up, mut down) = (q, q);
                    up[i] += h;
                    down[i] -= h;
                    let fd = normal
                        .dot(&(point(&up, j, s, &mut points) - point(&down, j, s, &mut points)))
                        / (2.0 * h);
                    assert!(
                        (row[i] - fd).abs() < 1e-8,
                        "j {j} s {s} i {i}: {} vs {fd}",
                        row[i]
                    );
                }
            }
        }
    }

    fn filter(n: usize, k: usize) -> SafetyFilter {
        let settings = crate::FilterSettings {
            barrier_rows: k,
            ..crate::FilterSettings::new(0.001, 10.0)
        };
        SafetyFilter::new(&vec![3.0; n], &vec![30.0; n], settings).unwrap()
    }

    /// A link in a 0.6-m neck gets a row for each wall, and keeps its row
    /// with the last normal when it touches one.
    #[test]
    fn both_walls_and_contact_keep_rows() {
        let arm = Arm::new(2, 1.0).unwrap();
        let config = SafetyConfig::default();
        let neck = vec![
            vec![Vector2::new(-5.0, 0.3), Vector2::new(5.0, 0.3)],
            vec![Vector2::new(-5.0, -0.3), Vector2::new(5.0, -0.3)],
        ];
        let mut b = Barriers::new(&arm, &config, &neck);
        let mut f = filter(2, 8);
        b.fill(&[0.0, 0.0], &mut f);
        assert_eq!(b.nearest.len(), 4, "each link, each wall");
        let normals: Vec<f64> = b.nearest.iter().map(|c| c.normal.y).collect();
        assert!(normals.iter().any(|y| *y > 0.99) && normals.iter().any(|y| *y < -0.99));
        // Up to 0.29 m below the upper wall, then onto it: the row stays, its
        // normal pointing down, its room negative.
        let lift = (0.29f64 / 2.0).asin();
        b.fill(&[lift, 0.0], &mut f);
        let touch = (0.3f64 / 2.0).asin() + 0.01;
        b.fill(&[touch, 0.0], &mut f);
        let upper = b
            .nearest
            .iter()
            .find(|c| c.link == 1 && c.normal.y < -0.99)
            .expect("the row through contact");
        assert!(upper.room < -config.clearance_m, "{upper:?}");
    }

    /// A folded arm gets self rows.
    #[test]
    fn folded_links_get_self_rows() {
        let arm = Arm::new(4, 1.0).unwrap();
        let config = SafetyConfig::default();
        let mut b = Barriers::new(&arm, &config, &[]);
        let mut f = filter(4, 8);
        let fold = std::f64::consts::PI - 0.2;
        b.fill(&[0.0, fold, 0.0, 0.0], &mut f);
        assert!(b
            .nearest
            .iter()
            .any(|c| matches!(c.feature, Feature::Link { .. })));
    }
}
