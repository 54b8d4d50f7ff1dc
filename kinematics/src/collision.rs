//! Distances between the arm's links and obstacle polylines, and between
//! non-adjacent links (self-collision). Plain segment geometry, no allocation.

use nalgebra::Vector2;

/// Nearest point to `p` on segment a–b.
pub fn closest_on_segment(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> Vector2<f64> {
    let ab = b - a;
    let len2 = ab.norm_squared();
    if len2 == 0.0 {
        return a;
    }
    let t = ((p - a).dot(&ab) / len2).clamp(0.0, 1.0);
    a + ab * t
}

fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Distance between segments p1–p2 and q1–q2 (0 when they cross).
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
    [
        (p1 - closest_on_segment(p1, q1, q2)).norm(),
        (p2 - closest_on_segment(p2, q1, q2)).norm(),
        (q1 - closest_on_segment(q1, p1, p2)).norm(),
        (q2 - closest_on_segment(q2, p1, p2)).norm(),
    ]
    .into_iter()
    .fold(f64::INFINITY, f64::min)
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
    let n = points.len().saturating_sub(1);
    let mut best = f64::INFINITY;
    for i in 0..n {
        for j in i + 2..n {
            best = best.min(segment_distance(
                points[i],
                points[i + 1],
                points[j],
                points[j + 1],
            ));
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
