//! Segment geometry against brute force: the nearest points between a link and
//! a wall, and the culled all-pairs self-collision search.

use kinematics::collision::{
    closest_link_pair, closest_points, nearest_obstacle_to_link, segment_distance,
};
use kinematics::Arm;
use nalgebra::Vector2;
use proptest::prelude::*;

fn v(x: f64, y: f64) -> Vector2<f64> {
    Vector2::new(x, y)
}

/// Distance between segments by dense sampling of both: an upper bound within
/// the sampling step.
fn sampled_distance(a0: Vector2<f64>, a1: Vector2<f64>, b0: Vector2<f64>, b1: Vector2<f64>) -> f64 {
    let steps = 400;
    let mut best = f64::INFINITY;
    for i in 0..=steps {
        let p = a0 + (a1 - a0) * (i as f64 / steps as f64);
        let c = kinematics::collision::closest_on_segment(p, b0, b1);
        best = best.min((p - c).norm());
    }
    best
}

proptest! {
    #[test]
    fn closest_points_are_on_the_segments_and_nearest(
        c in prop::array::uniform8(-3.0f64..3.0)
    ) {
        let (a0, a1, b0, b1) = (v(c[0], c[1]), v(c[2], c[3]), v(c[4], c[5]), v(c[6], c[7]));
        let (d, s, on_b) = closest_points(a0, a1, b0, b1);
        prop_assert!((0.0..=1.0).contains(&s));
        let on_a = a0 + (a1 - a0) * s;
        prop_assert!((d - (on_a - on_b).norm()).abs() < 1e-9);
        prop_assert!((d - segment_distance(a0, a1, b0, b1)).abs() < 1e-9);
        // No sampled pair is nearer than the answer; the answer is near the sampled best.
        let sampled = sampled_distance(a0, a1, b0, b1);
        prop_assert!(d <= sampled + 1e-9);
        prop_assert!(sampled - d < 0.05, "{} vs sampled {}", d, sampled);
    }

    #[test]
    fn culled_self_collision_matches_all_pairs(
        q in prop::collection::vec(-2.5f64..2.5, 3..24)
    ) {
        let arm = Arm::new(q.len(), 1.0).unwrap();
        let mut points = Vec::new();
        arm.joint_positions_into(&q, &mut points);
        let mut brute = f64::INFINITY;
        for i in 0..q.len() {
            for j in i + 2..q.len() {
                brute = brute.min(segment_distance(points[i], points[i + 1], points[j], points[j + 1]));
            }
        }
        let (d, i, j) = closest_link_pair(&points).unwrap();
        prop_assert!(j >= i + 2);
        prop_assert!((d - brute).abs() < 1e-12, "{} vs {}", d, brute);
    }
}

#[test]
fn link_normal_points_from_the_wall_to_the_link() {
    // A wall corner between two joints that are both far from it.
    let wall = vec![vec![v(1.0, 0.3), v(1.0, 2.0)]];
    let (d, s, n) = nearest_obstacle_to_link(v(0.0, 0.0), v(2.0, 0.0), &wall).unwrap();
    assert!(
        (d - 0.3).abs() < 1e-15 && (s - 0.5).abs() < 1e-15,
        "{d} {s}"
    );
    assert!((n - v(0.0, -1.0)).norm() < 1e-15);
    assert!(
        nearest_obstacle_to_link(v(0.0, 1.0), v(2.0, 1.0), &wall).is_none(),
        "touching"
    );
    assert!(closest_link_pair(&[v(0.0, 0.0), v(1.0, 0.0), v(1.0, 1.0)]).is_none());
}
