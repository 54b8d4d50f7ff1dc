//! The IKs' cycle (`solve_into`: polygon, pinv, nn) makes no heap allocation after warm-up.

use bus::alloc_count::{count, Counting};
use ik::{Network, NnIk};
use ik::{PinvIk, PolygonIk, Setpoint};
use kinematics::{Arm, ShapeParams, Structure};
use nalgebra::Vector2;

#[global_allocator]
static ALLOC: Counting = Counting;

/// The Fig. 6 circle for P_n at cycle c (1 ms steps, 3 s a turn).
fn setpoint(n: usize, c: usize) -> Setpoint {
    let w = std::f64::consts::TAU / 3.0;
    let phi = w * c as f64 * 0.001;
    let (s, co) = phi.sin_cos();
    let r = 0.5;
    let centre = Vector2::new(1.0, 1.0) * (n as f64 / 3.0);
    Setpoint {
        position: centre + r * Vector2::new(co, s),
        velocity: r * w * Vector2::new(-s, co),
        acceleration: -r * w * w * Vector2::new(co, s),
        structure: Structure::arc(n, false).unwrap(),
        line: ShapeParams::default(),
        line_rates: ShapeParams::default(),
        line_accelerations: ShapeParams::default(),
    }
}

#[test]
fn an_ik_cycle_allocates_nothing() {
    for n in [3, 6, 24, 100] {
        let arm = Arm::new(n, 1.0).unwrap();
        let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut polygon = PolygonIk::new(&arm);
        let mut pinv = PinvIk::new(&arm);
        // The network covers n ≤ 24; n = 100 runs it on a file trained to 24
        // links only where it is refused, so it is timed up to 24.
        let mut nn = (n <= 24).then(|| NnIk::new(&arm, Network::built_in(n).unwrap()).unwrap());
        let start = {
            let sp = setpoint(n, 0);
            let p = sp.structure.inverse(1.0, sp.position, 0.0).unwrap();
            let mut j = vec![0.0; n];
            sp.structure.joint_angles_into(&p, &mut j).unwrap();
            j
        };
        polygon.reset_to(&start);
        pinv.reset_to(&start);
        if let Some(nn) = nn.as_mut() {
            nn.reset_to(&start);
            nn.solve_into(&setpoint(n, 0), &mut q, &mut qd, &mut qdd)
                .unwrap();
        }
        polygon
            .solve_into(&setpoint(n, 0), &mut q, &mut qd, &mut qdd)
            .unwrap();
        pinv.solve_into(&setpoint(n, 0), 0.001, &mut q, &mut qd, &mut qdd)
            .unwrap();
        let (allocations, _) = count(|| {
            for c in 1..3000 {
                let sp = setpoint(n, c);
                polygon.solve_into(&sp, &mut q, &mut qd, &mut qdd).unwrap();
                pinv.solve_into(&sp, 0.001, &mut q, &mut qd, &mut qdd)
                    .unwrap();
                if let Some(nn) = nn.as_mut() {
                    nn.solve_into(&sp, &mut q, &mut qd, &mut qdd).unwrap();
                }
            }
        });
        assert_eq!(allocations, 0, "n = {n}");
    }
}
