//! The closed-loop certification harness: the safety filter (rows, QP and
//! certificate, `safety::cycle::FilterCycle`) and the drive it certifies
//! against (`kinematics::Drive`, the arithmetic arm_sim runs), in one
//! process, no IPC.
//!
//! Thousands of seeded trials start at rest outside every margin (a
//! certified start) and are driven by adversarial nominals — random, pushed
//! into the nearest obstacle, bang-bang at full speed — with the faults the
//! drive must ride out: holds of 1..=H+3 ticks with no command (the drive
//! holds, then brakes on its own), stale brakes from safety, actuator lag 0
//! and τ. Geometries: a bottle's neck, a wall corner, random polygons; n = 3,
//! 6, 24 and 100, with fewer barrier rows than links for the long arms.
//!
//! Every tick, until the arm is at rest after the trial, the harness checks
//! with geometry of its own (not `kinematics::collision`): every link at
//! least d_safe − ε from every obstacle segment, every two links that share
//! no joint at least the self margin − ε apart, and every joint limit
//! (velocity, the acceleration step against the arm's velocity, position).
//! A QP fallback (no answer at all) fails the trial too. At least 80 % of the
//! trials of each test must have had a barrier row binding (the nominal broke
//! one), so the harness exercises the rows, not free space.
//!
//! `without_the_certificate_the_checks_fail` runs the same trials with the
//! certificate removed (the QP's answer straight to the drive) and requires
//! breaches: the harness can see what the certificate prevents.

use config::PerJoint;
use config::StackConfig;
use kinematics::{Arm, Drive};
use nalgebra::Vector2;
use safety::cycle::FilterCycle;
use safety::Outcome;

/// Shortfall allowed below a margin, m: the last bits of two geometry codes.
const EPS: f64 = 1e-6;
/// Ticks of one trial, before the arm is braked to rest.
const TICKS: usize = 200;

struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.0 = x;
        x
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Geometry {
    Neck,
    Corner,
    Polygons,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Nominal {
    Random,
    IntoObstacle,
    FullSpeed,
}

/// Independent geometry: distance from `p` to segment a–b.
fn point_segment(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.dot(&ab);
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm()
}

/// Independent geometry: distance between segments (0 when they cross),
/// from orientation signs and the four endpoint distances.
fn segments(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>, d: Vector2<f64>) -> f64 {
    let orient = |p: Vector2<f64>, q: Vector2<f64>, r: Vector2<f64>| {
        (q.x - p.x) * (r.y - p.y) - (q.y - p.y) * (r.x - p.x)
    };
    let (o1, o2, o3, o4) = (
        orient(a, b, c),
        orient(a, b, d),
        orient(c, d, a),
        orient(c, d, b),
    );
    if o1 * o2 < 0.0 && o3 * o4 < 0.0 {
        return 0.0;
    }
    point_segment(a, c, d)
        .min(point_segment(b, c, d))
        .min(point_segment(c, a, b))
        .min(point_segment(d, a, b))
}

struct World {
    obstacles: Vec<Vec<Vector2<f64>>>,
    segs: Vec<[Vector2<f64>; 2]>,
}

impl World {
    fn new(obstacles: Vec<Vec<Vector2<f64>>>) -> Self {
        let segs = obstacles
            .iter()
            .flat_map(|p| p.windows(2).map(|w| [w[0], w[1]]))
            .collect();
        World { obstacles, segs }
    }
    fn clearance(&self, points: &[Vector2<f64>]) -> f64 {
        let mut best = f64::INFINITY;
        for link in points.windows(2) {
            for s in &self.segs {
                best = best.min(segments(link[0], link[1], s[0], s[1]));
            }
        }
        best
    }
}

fn self_clearance(points: &[Vector2<f64>]) -> f64 {
    let n = points.len() - 1;
    let mut best = f64::INFINITY;
    for i in 0..n {
        for j in i + 2..n {
            best = best.min(segments(points[i], points[i + 1], points[j], points[j + 1]));
        }
    }
    best
}

fn geometry(kind: Geometry, n: usize, l: f64, start: &[f64], rng: &mut Rng) -> World {
    let reach = n as f64 * l;
    let p = Vector2::new;
    let obstacles = match kind {
        Geometry::Neck => {
            // A bottle's neck 0.6·l wide, its mouth halfway out, along +x.
            let (y0, x0) = (rng.range(-0.15, 0.15) * l, rng.range(0.35, 0.6) * reach);
            let (half, x1) = (0.3 * l, 1.3 * reach);
            vec![
                vec![
                    p(x0, y0 + half),
                    p(x1, y0 + half),
                    p(x1, y0 + half + 0.5 * l),
                ],
                vec![
                    p(x0, y0 - half),
                    p(x1, y0 - half),
                    p(x1, y0 - half - 0.5 * l),
                ],
            ]
        }
        Geometry::Corner => {
            // An inner corner just ahead of the arm's tip, its walls reaching
            // back along the arm on both sides.
            let mut points = Vec::new();
            Arm::new(n, l)
                .unwrap()
                .joint_positions_into(start, &mut points);
            let (tip, before) = (points[n], points[n - 1]);
            let ahead = (tip - before) / l;
            let turn = |v: Vector2<f64>, a: f64| {
                p(v.x * a.cos() - v.y * a.sin(), v.x * a.sin() + v.y * a.cos())
            };
            let vertex = tip + turn(ahead, rng.range(-0.6, 0.6)) * rng.range(0.15, 0.8) * l;
            let back = -ahead * reach;
            vec![vec![
                vertex + turn(back, 0.75),
                vertex,
                vertex + turn(back, -0.75),
            ]]
        }
        Geometry::Polygons => (0..4)
            .map(|_| {
                // Beside a random point of the arm's start, on a random side.
                let mut points = Vec::new();
                Arm::new(n, l)
                    .unwrap()
                    .joint_positions_into(start, &mut points);
                let j = rng.below(n);
                let along = points[j] + (points[j + 1] - points[j]) * rng.unit();
                let t = (points[j + 1] - points[j]) / l;
                let side = if rng.unit() < 0.5 { 1.0 } else { -1.0 };
                let size = rng.range(0.2, 0.6) * l;
                let gap = rng.range(0.1, 0.8) * l;
                let centre = along + p(-t.y, t.x) * side * (size + gap);
                let corners = 3 + rng.below(3);
                let mut poly: Vec<_> = (0..corners)
                    .map(|k| {
                        let a = k as f64 / corners as f64 * std::f64::consts::TAU;
                        centre + p(a.cos(), a.sin()) * size * rng.range(0.6, 1.0)
                    })
                    .collect();
                poly.push(poly[0]);
                poly
            })
            .collect(),
    };
    World::new(obstacles)
}

struct Setup {
    n: usize,
    hold: u32,
    lag: f64,
    rows: usize,
}

impl Setup {
    fn link_length(&self) -> f64 {
        6.0 / self.n.max(6) as f64
    }
    fn config(&self) -> StackConfig {
        let mut c = StackConfig::default();
        let l = self.link_length();
        c.links = self.n;
        c.link_length = l;
        c.deadline_ms = f64::from(self.hold) * 1e3 / c.rate_hz;
        c.arm.actuator_lag_s = self.lag;
        // The tip about as fast for every n: 3 rad/s per joint at n ≤ 6.
        let v = 3.0 * 6.0 / self.n.max(6) as f64;
        c.limits.joint_velocity = PerJoint::All(v);
        c.limits.joint_acceleration = PerJoint::All(10.0 * v);
        c.limits.joint_position_min = Some(PerJoint::All(-2.6));
        c.limits.joint_position_max = Some(PerJoint::All(2.6));
        c.safety.barrier_rows = self.rows;
        c.safety.clearance_m = 0.05 * l;
        c.safety.self_clearance_m = 0.01 * l;
        c.safety.activation_m = 2.0 * l;
        c.safety.barrier_rate = 5.0;
        c.validate().expect("harness config");
        c
    }
}

#[derive(Debug, Default)]
struct Tally {
    trials: usize,
    ticks: u64,
    binding_trials: usize,
    refused: u64,
    /// Brakes for want of any QP answer (bad input): must stay 0.
    fallbacks: u64,
    /// QP answers with the barrier rows dropped (infeasible with them), which
    /// the certificate then judged like any other.
    relaxed: u64,
    /// Refused answers of which a share beside the brake passed.
    blended: u64,
    /// Smallest (clearance − d_safe) and (self clearance − self margin) seen, m.
    worst_obstacle_slack: f64,
    worst_self_slack: f64,
    breaches: u64,
    failures: Vec<String>,
    /// (geometry, nominal) → (trials, trials with a row binding).
    by_case: std::collections::BTreeMap<String, (usize, usize)>,
}

/// One trial: returns false when it could not find a certified start.
fn trial(
    setup: &Setup,
    kind: Geometry,
    mode: Nominal,
    seed: u64,
    certified: bool,
    tally: &mut Tally,
) -> bool {
    let mut rng = Rng::new(seed);
    let config = setup.config();
    let (n, l) = (setup.n, setup.link_length());
    let arm = Arm::new(n, l).unwrap();
    let (d_safe, d_self) = (config.safety.clearance_m, config.safety.self_clearance_m);
    let vmax = config.velocity_limits();
    let amax = config.acceleration_limits();
    let (qmin, qmax) = config.position_limits().unwrap();
    let dt = config.period_s();
    let mut points = Vec::new();
    // A certified start: at rest, outside every margin, inside the bounds.
    let spread = match kind {
        Geometry::Neck => 0.12,
        _ => 0.9,
    };
    let mut q = vec![0.0; n];
    let mut world = World::new(Vec::new());
    let found = (0..200).any(|_| {
        // The relative angles of a long arm shrink with n, so that it reaches
        // out toward the obstacles instead of curling up at the base.
        let inner = (3.0 / n as f64).min(0.6);
        for (i, x) in q.iter_mut().enumerate() {
            *x = rng.range(-spread, spread) * if i == 0 { 1.0 } else { inner };
        }
        world = geometry(kind, n, l, &q, &mut rng);
        arm.joint_positions_into(&q, &mut points);
        world.clearance(&points) > d_safe + 0.02 * l && self_clearance(&points) > d_self + 0.02 * l
    });
    if !found {
        return false;
    }
    let mut filter = FilterCycle::new(&config, arm, world.obstacles.clone()).unwrap();
    let drive = Drive::new(&amax, dt, setup.lag, setup.hold);
    let mut v: Vec<f64> = vec![0.0; n];
    let mut applied = vec![0.0; n];
    let mut applied_age: Option<u32> = None;
    let mut nominal = vec![0.0; n];
    let mut out = vec![0.0; n];
    let mut row = vec![0.0; n];
    let (mut hold_left, mut stale_left) = (0u32, 0u32);
    let mut refused = 0u64;
    let mut fallbacks = 0u64;
    let mut relaxed = 0u64;
    let barrier_misses_before = filter.filter.fast_path_misses().barrier;
    let what = format!(
        "{kind:?} {mode:?} n {n} H {} lag {} seed {seed}",
        setup.hold, setup.lag
    );
    let mut redraw = 0usize;
    let mut tick = 0usize;
    loop {
        let running = tick < TICKS;
        let at_rest = v.iter().all(|x| x.abs() < 1e-7);
        if !running && at_rest {
            break;
        }
        if tick > TICKS + 200_000 {
            tally.failures.push(format!("{what}: never came to rest"));
            break;
        }
        // The nominal of this tick.
        if running {
            match mode {
                Nominal::Random => {
                    if tick >= redraw {
                        for (x, vm) in nominal.iter_mut().zip(&vmax) {
                            *x = rng.range(-1.0, 1.0) * vm;
                        }
                        redraw = tick + 20 + rng.below(60);
                    }
                }
                Nominal::FullSpeed => {
                    if tick == 0 {
                        for (x, vm) in nominal.iter_mut().zip(&vmax) {
                            *x = if rng.unit() < 0.5 { -vm } else { *vm };
                        }
                    }
                    for x in nominal.iter_mut() {
                        if rng.unit() < 1.0 / 40.0 {
                            *x = -*x;
                        }
                    }
                }
                Nominal::IntoObstacle => {
                    // Full speed along −nᵀJ_c for the nearest link point.
                    arm.joint_positions_into(&q, &mut points);
                    let mut best = (f64::INFINITY, 1, 0.0, Vector2::new(1.0, 0.0));
                    for j in 0..n {
                        for s in &world.segs {
                            let (d, f, c) = kinematics::collision::closest_points(
                                points[j],
                                points[j + 1],
                                s[0],
                                s[1],
                            );
                            if d < best.0 && d > 0.0 {
                                let p = points[j] + (points[j + 1] - points[j]) * f;
                                best = (d, j + 1, f, (p - c) / d);
                            }
                        }
                    }
                    safety::barrier::link_point_row(&q, l, best.1, best.2, best.3, &mut row);
                    let scale = row
                        .iter()
                        .zip(&vmax)
                        .map(|(r, vm)| r.abs() / vm)
                        .fold(0.0, f64::max);
                    for i in 0..n {
                        nominal[i] = if scale > 0.0 { -row[i] / scale } else { 0.0 };
                    }
                }
            }
            // Faults: a gap in the commands, or a stale brake.
            if hold_left == 0 && stale_left == 0 {
                let r = rng.unit();
                if r < 0.03 {
                    hold_left = 1 + rng.below(setup.hold as usize + 3) as u32;
                } else if r < 0.045 {
                    stale_left = 1 + rng.below(20) as u32;
                }
            }
        }
        // What the drive gets for this state: a command, the brake, or nothing.
        let message = if !running || stale_left > 0 {
            stale_left = stale_left.saturating_sub(1);
            Some(None)
        } else if hold_left > 0 {
            hold_left -= 1;
            None
        } else {
            let outcome = if certified {
                filter.filter_nominal(&nominal, &q, &v, &mut out)
            } else {
                filter.uncertified_nominal(&nominal, &q, &v, &mut out)
            };
            match outcome {
                Outcome::BadInput => {
                    fallbacks += 1;
                    Some(None)
                }
                Outcome::Relaxed => {
                    relaxed += 1;
                    Some(Some(()))
                }
                Outcome::Blended => {
                    tally.blended += 1;
                    Some(Some(()))
                }
                Outcome::Refused => {
                    refused += 1;
                    Some(None)
                }
                _ => Some(Some(())),
            }
        };
        // The drive (arm_sim's rules).
        let braking = match message {
            Some(Some(())) => {
                applied.copy_from_slice(&out);
                applied_age = Some(0);
                false
            }
            Some(None) => true,
            None => match applied_age {
                Some(age) if age < setup.hold => {
                    applied_age = Some(age + 1);
                    false
                }
                _ => true,
            },
        };
        if braking {
            applied_age = None;
            drive.brake_into(&v, &mut applied);
        }
        for i in 0..n {
            let step = (applied[i] - v[i]).abs();
            let over_speed = applied[i].abs() > vmax[i] * (1.0 + 1e-9) && !braking;
            if step > amax[i] * dt * (1.0 + 1e-9) || over_speed || !applied[i].is_finite() {
                tally.failures.push(format!(
                    "{what}: tick {tick} joint {i}: command {} at velocity {} (limits {} rad/s, {} rad/s²)",
                    applied[i], v[i], vmax[i], amax[i]
                ));
                tally.breaches += 1;
            }
        }
        drive.step(&mut q, &mut v, &applied);
        tick += 1;
        for i in 0..n {
            if q[i] < qmin[i] || q[i] > qmax[i] {
                tally.failures.push(format!(
                    "{what}: tick {tick} joint {i} at {} rad, outside its bounds",
                    q[i]
                ));
                tally.breaches += 1;
            }
        }
        arm.joint_positions_into(&q, &mut points);
        let slack = world.clearance(&points) - d_safe;
        let own = self_clearance(&points) - d_self;
        tally.worst_obstacle_slack = tally.worst_obstacle_slack.min(slack);
        tally.worst_self_slack = tally.worst_self_slack.min(own);
        if slack < -EPS || own < -EPS {
            tally.breaches += 1;
            if tally.failures.len() < 20 {
                tally.failures.push(format!(
                    "{what}: tick {tick}: clearance {:.6} m (d_safe {d_safe}), self {:.6} m (margin {d_self})",
                    slack + d_safe,
                    own + d_self
                ));
            }
        }
    }
    tally.trials += 1;
    tally.ticks += tick as u64;
    tally.refused += refused;
    tally.fallbacks += fallbacks;
    tally.relaxed += relaxed;
    let binding = filter.filter.fast_path_misses().barrier > barrier_misses_before;
    tally.binding_trials += usize::from(binding);
    let case = tally
        .by_case
        .entry(format!("{kind:?}/{mode:?}"))
        .or_default();
    case.0 += 1;
    case.1 += usize::from(binding);
    if fallbacks > 0 && certified && tally.failures.len() < 20 {
        tally
            .failures
            .push(format!("{what}: {fallbacks} QP fallbacks"));
    }
    true
}

/// `trials` trials of setups over `ns`, every geometry, nominal and lag.
fn harness(ns: &[(usize, usize)], trials: usize, seed: u64, certified: bool) -> Tally {
    let mut tally = Tally::default();
    let geometries = [Geometry::Neck, Geometry::Corner, Geometry::Polygons];
    // Twice as many pushed into the nearest obstacle as the others.
    let modes = [
        Nominal::Random,
        Nominal::IntoObstacle,
        Nominal::FullSpeed,
        Nominal::IntoObstacle,
    ];
    let mut k = 0u64;
    let mut attempts = 0;
    while tally.trials < trials && attempts < 4 * trials {
        attempts += 1;
        k += 1;
        let (n, rows) = ns[(k as usize) % ns.len()];
        let setup = Setup {
            n,
            hold: [1, 3, 5][(k as usize / 3) % 3],
            lag: if k.is_multiple_of(2) { 0.0 } else { 0.004 },
            rows,
        };
        let kind = geometries[(k as usize) % 3];
        let mode = modes[(k as usize / 2) % modes.len()];
        trial(
            &setup,
            kind,
            mode,
            seed.wrapping_add(k),
            certified,
            &mut tally,
        );
    }
    tally
}

fn assert_certified(name: &str, tally: &Tally, trials: usize) {
    println!(
        "{name}: {} trials, {} ticks, {} commands refused ({:.2} %), {} blended, {} relaxed, {} fallbacks, barrier row binding in {} trials ({:.1} %), worst clearance − d_safe {:.6} m, worst self slack {:.6} m, {} breaches",
        tally.trials,
        tally.ticks,
        tally.refused,
        100.0 * tally.refused as f64 / tally.ticks.max(1) as f64,
        tally.blended,
        tally.relaxed,
        tally.fallbacks,
        tally.binding_trials,
        100.0 * tally.binding_trials as f64 / tally.trials.max(1) as f64,
        tally.worst_obstacle_slack,
        tally.worst_self_slack,
        tally.breaches
    );
    println!("{name}: binding by case {:?}", tally.by_case);
    assert_eq!(tally.trials, trials, "{name}: certified starts not found");
    assert!(
        tally.failures.is_empty(),
        "{name}:\n{}",
        tally.failures.join("\n")
    );
    assert_eq!(tally.breaches, 0);
    assert_eq!(tally.fallbacks, 0);
    assert!(
        tally.binding_trials * 10 >= trials * 8,
        "{name}: a barrier row bound in only {} of {trials} trials",
        tally.binding_trials
    );
}

#[test]
fn three_links_keep_every_margin() {
    let trials = 3000;
    let tally = harness(&[(3, 8)], trials, 1_000, true);
    assert_certified("n = 3", &tally, trials);
}

#[test]
fn six_links_keep_every_margin() {
    let trials = 4000;
    let tally = harness(&[(6, 8)], trials, 2_000_000, true);
    assert_certified("n = 6", &tally, trials);
}

#[test]
fn twenty_four_links_with_eight_rows_keep_every_margin() {
    let trials = 2400;
    let tally = harness(&[(24, 8)], trials, 3_000_000, true);
    assert_certified("n = 24", &tally, trials);
}

#[test]
fn a_hundred_links_with_twelve_rows_keep_every_margin() {
    let trials = 600;
    let tally = harness(&[(100, 12)], trials, 4_000_000, true);
    assert_certified("n = 100", &tally, trials);
}

/// The same harness with the certificate removed: the QP's rows alone let
/// links through d_safe, so the checks above can fail.
#[test]
fn without_the_certificate_the_checks_fail() {
    let trials = 300;
    let tally = harness(&[(3, 8), (6, 8)], trials, 1_000, false);
    println!(
        "without the certificate: {} trials, {} breaches, worst clearance − d_safe {:.4} m",
        tally.trials, tally.breaches, tally.worst_obstacle_slack
    );
    assert!(
        tally.breaches > 0 && tally.worst_obstacle_slack < -1e-3,
        "the rows alone kept every margin: the harness would not see a missing certificate"
    );
}
