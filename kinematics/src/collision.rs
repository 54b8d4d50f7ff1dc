//! Distances between the arm's links and obstacle polylines, and between
//! non-adjacent links (self-collision). Plain segment geometry, no allocation.

use nalgebra::Vector2;

/// The segments of polylines `obstacles`, in order; a polyline of one
/// point is a point obstacle (a segment of zero length).
pub fn segments_of(obstacles: &[Vec<Vector2<f64>>]) -> Vec<[Vector2<f64>; 2]> {
    let mut segments = Vec::new();
    for poly in obstacles {
        match poly.len() {
            0 => {}
            1 => segments.push([poly[0], poly[0]]),
            _ => segments.extend(poly.windows(2).map(|w| [w[0], w[1]])),
        }
    }
    segments
}

/// Nearest point to `p` on segment a–b.
#[inline]
pub fn closest_on_segment(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> Vector2<f64> {
    let ab = b - a;
    let len2 = ab.norm_squared();
    if len2 == 0.0 {
        return a;
    }
    let t = ((p - a).dot(&ab) / len2).clamp(0.0, 1.0);
    a + ab * t
}

#[inline]
fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Distance between segments p1–p2 and q1–q2 (0 when they cross).
#[inline]
pub fn segment_distance(
    p1: Vector2<f64>,
    p2: Vector2<f64>,
    q1: Vector2<f64>,
    q2: Vector2<f64>,
) -> f64 {
    let (r, s) = (p2 - p1, q2 - q1);
    let denom = cross(r, s);
    if denom != 0.0 {
        let t = cross(q1 - p1, s) / denom;
        let u = cross(q1 - p1, r) / denom;
        if (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u) {
            return 0.0;
        }
    }
    // The nearest pair has an end of one segment in it: one root, at the end.
    (p1 - closest_on_segment(p1, q1, q2))
        .norm_squared()
        .min((p2 - closest_on_segment(p2, q1, q2)).norm_squared())
        .min((q1 - closest_on_segment(q1, p1, p2)).norm_squared())
        .min((q2 - closest_on_segment(q2, p1, p2)).norm_squared())
        .sqrt()
}

/// Nearest points of segments a0–a1 and b0–b1: (distance, fraction s along a,
/// point on b). Crossing segments give distance 0 at the crossing.
#[inline]
pub fn closest_points(
    a0: Vector2<f64>,
    a1: Vector2<f64>,
    b0: Vector2<f64>,
    b1: Vector2<f64>,
) -> (f64, f64, Vector2<f64>) {
    let (r, q) = (a1 - a0, b1 - b0);
    let denom = cross(r, q);
    if denom != 0.0 {
        let t = cross(b0 - a0, q) / denom;
        let u = cross(b0 - a0, r) / denom;
        if (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u) {
            return (0.0, t, a0 + r * t);
        }
    }
    let fraction = |p: Vector2<f64>| {
        let len2 = r.norm_squared();
        if len2 == 0.0 {
            0.0
        } else {
            ((p - a0).dot(&r) / len2).clamp(0.0, 1.0)
        }
    };
    // Disjoint segments are nearest at an endpoint of one of them.
    let mut best = (f64::INFINITY, 0.0, b0);
    for (s, p) in [(0.0, a0), (1.0, a1)] {
        let c = closest_on_segment(p, b0, b1);
        let d = (p - c).norm();
        if d < best.0 {
            best = (d, s, c);
        }
    }
    for p in [b0, b1] {
        let s = fraction(p);
        let d = (a0 + r * s - p).norm();
        if d < best.0 {
            best = (d, s, p);
        }
    }
    best
}

/// The obstacle point nearest to link a0–a1: (distance, fraction s along the
/// link, unit normal from the obstacle towards the link). `None` without
/// obstacles or when the link touches one (no normal).
pub fn nearest_obstacle_to_link(
    a0: Vector2<f64>,
    a1: Vector2<f64>,
    obstacles: &[Vec<Vector2<f64>>],
) -> Option<(f64, f64, Vector2<f64>)> {
    let mut best: Option<(f64, f64, Vector2<f64>)> = None;
    for poly in obstacles {
        for seg in poly.windows(2) {
            let (d, s, c) = closest_points(a0, a1, seg[0], seg[1]);
            if best.is_none_or(|(bd, _, _)| d < bd) {
                best = Some((d, s, c));
            }
        }
    }
    let (d, s, c) = best?;
    let p = a0 + (a1 - a0) * s;
    (d > 0.0).then(|| (d, s, (p - c) / d))
}

/// Smallest distance between any link (consecutive `points`) and any segment of
/// any polyline in `obstacles`; ∞ without obstacles.
pub fn clearance(points: &[Vector2<f64>], obstacles: &[Vec<Vector2<f64>>]) -> f64 {
    let mut best = f64::INFINITY;
    for link in points.windows(2) {
        for poly in obstacles {
            for seg in poly.windows(2) {
                best = best.min(segment_distance(link[0], link[1], seg[0], seg[1]));
            }
        }
    }
    best
}

/// Smallest distance between two links that share no joint; ∞ for n < 3.
pub fn self_clearance(points: &[Vector2<f64>]) -> f64 {
    closest_link_pair(points).map_or(f64::INFINITY, |(d, _, _)| d)
}

/// The two links (0-based) that share no joint and are nearest each other, with
/// their distance; `None` for fewer than 3 links. Pairs whose midpoints are too
/// far apart to beat the best so far are skipped, so a spread-out arm costs
/// far less than all O(n²) segment tests.
pub fn closest_link_pair(points: &[Vector2<f64>]) -> Option<(f64, usize, usize)> {
    let n = points.len().saturating_sub(1);
    let mut best: Option<(f64, usize, usize)> = None;
    for i in 0..n {
        let (a0, a1) = (points[i], points[i + 1]);
        let (mid_a, half_a) = ((a0 + a1) * 0.5, (a1 - a0).norm() * 0.5);
        for j in i + 2..n {
            let (b0, b1) = (points[j], points[j + 1]);
            if let Some((d, _, _)) = best {
                let bound = ((b0 + b1) * 0.5 - mid_a).norm() - half_a - (b1 - b0).norm() * 0.5;
                if bound >= d {
                    continue;
                }
            }
            let d = segment_distance(a0, a1, b0, b1);
            if best.is_none_or(|(bd, _, _)| d < bd) {
                best = Some((d, i, j));
            }
        }
    }
    best
}

/// The nearest obstacle point to `p`: (distance, unit normal from the obstacle
/// towards `p`). `None` without obstacles or when `p` lies on one.
pub fn nearest_obstacle(
    p: Vector2<f64>,
    obstacles: &[Vec<Vector2<f64>>],
) -> Option<(f64, Vector2<f64>)> {
    let mut best: Option<(f64, Vector2<f64>)> = None;
    for poly in obstacles {
        for seg in poly.windows(2) {
            let c = closest_on_segment(p, seg[0], seg[1]);
            let d = (p - c).norm();
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, p - c));
            }
        }
    }
    best.and_then(|(d, v)| (d > 0.0).then(|| (d, v / d)))
}
