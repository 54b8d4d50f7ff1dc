//! When the 3D scene is drawn, the same in the recording and in the live
//! view: the arm [`SCENE_HZ`] times a second of the stack's clock (on the
//! first state at or past each step of a 1/[`SCENE_HZ`] grid that starts at
//! the first state, so a starved observer that drains a burst still draws
//! it at that rate; after a stall longer than a step the grid starts again
//! there, with no burst of drawings), and the world with the root frame on
//! the same kind of grid of [`WORLD_PERIOD_NS`] (a viewer that joins late,
//! or a file opened in the middle, still gets it). What is drawn is
//! [`crate::draw`]'s; this only holds the newest inputs and says when.

use bus::messages::{
    link_bit, CommandHeader, ReferenceHeader, StateHeader, TrackingMsg, BINDING_WORDS,
};
use bus::observer::WallClock;
use foxglove::messages::{FrameTransform, SceneUpdate};
use nalgebra::Vector2;

use crate::channels::Channel;
use crate::draw::{arm_scene, stamp, transform, world_scene, ArmPose, ROOT_FRAME, TASK_FRAME};
use crate::world::World;

/// The arm's drawings per second of the stack's clock.
pub const SCENE_HZ: u64 = 50;
/// The world is drawn again after this much of the stack's clock, ns.
pub const WORLD_PERIOD_NS: u64 = 1_000_000_000;
/// The arm's grid step, ns.
pub const ARM_PERIOD_NS: u64 = 1_000_000_000 / SCENE_HZ;

/// Whether a grid of `period` whose next step is `next` is due at `ns`;
/// if so, moves it on a step (or, past a stall, starts it again at `ns`).
/// (Public for the tests that count a recording's drawings.)
pub fn due(next: &mut Option<u64>, ns: u64, period: u64) -> bool {
    if next.is_some_and(|t| ns < t) {
        return false;
    }
    let step = next.map_or(ns, |t| t) + period;
    *next = Some(if step > ns { step } else { ns + period });
    true
}

/// One message of the scene, for the channel it is given with.
pub enum Drawn<'a> {
    Scene(&'a SceneUpdate),
    Transform(&'a FrameTransform),
}

/// How many state cycles of targets and commands the scene keeps: more
/// than an observer's drain holds (its taps' 128-sample buffers).
const BY_CYCLE: usize = 256;

/// What came for one state cycle (`cycle + 1`; 0: nothing yet).
#[derive(Clone, Copy, Default)]
struct ForCycle {
    key: u64,
    target: Option<Vector2<f64>>,
    /// The links whose barrier rows bound a command of this state.
    binding: [u64; BINDING_WORDS],
}

/// The scene's inputs by state cycle and when it was last drawn. An
/// observer drains its taps in bursts (every topic, then the next), so each
/// drawing takes the target and the commands of its own state's cycle, not
/// the newest ones.
pub struct Scene {
    world: World,
    /// Targets and binding links, by state cycle (`cycle % BY_CYCLE`).
    by_cycle: Vec<ForCycle>,
    /// The newest target (for a state whose own has not come).
    target: Option<Vector2<f64>>,
    /// The last drawn state's cycle: a drawing's links show the binding
    /// rows of every command since.
    drawn_cycle: Option<u64>,
    /// The newest state's joints, and its cycle, task cycle and stamp while
    /// it is not drawn.
    q: Vec<f64>,
    pending: Option<(u64, i64, u64)>,
    /// The IK's reference joints by task cycle (`run_cycle % BY_CYCLE`, n
    /// values each, sized at the first reference), and the task cycle each
    /// slot holds.
    planned_q: Vec<f64>,
    planned_key: Vec<Option<i64>>,
    planned_points: Vec<Vector2<f64>>,
    /// The arm's points and its links' colours, reused every drawing.
    points: Vec<Vector2<f64>>,
    binding: Vec<bool>,
    /// The next step of each grid, ns of the stack's clock.
    next_arm_ns: Option<u64>,
    next_world_ns: Option<u64>,
    /// Drawings of the arm so far.
    pub drawings: u64,
}

impl Scene {
    pub fn new(world: World) -> Self {
        let n = world.arm.links();
        Scene {
            world,
            by_cycle: vec![ForCycle::default(); BY_CYCLE],
            target: None,
            drawn_cycle: None,
            q: Vec::with_capacity(n),
            pending: None,
            planned_q: Vec::new(),
            planned_key: vec![None; BY_CYCLE],
            planned_points: Vec::with_capacity(n + 1),
            points: Vec::with_capacity(n + 1),
            binding: Vec::with_capacity(n),
            next_arm_ns: None,
            next_world_ns: None,
            drawings: 0,
        }
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// The entry of state cycle `cycle`, emptied if it held an older one.
    fn entry(&mut self, cycle: u64) -> &mut ForCycle {
        let e = &mut self.by_cycle[(cycle % BY_CYCLE as u64) as usize];
        if e.key != cycle + 1 {
            *e = ForCycle {
                key: cycle + 1,
                ..ForCycle::default()
            };
        }
        e
    }

    /// The planner's target for its state's drawing.
    pub fn on_tracking(&mut self, m: &TrackingMsg) {
        let target = Vector2::new(m.target[0], m.target[1]);
        self.entry(m.cycle).target = Some(target);
        self.target = Some(target);
    }

    /// The IK's reference joints (`[q_ref | q̇_ref | q̈_ref]`), for the
    /// drawing of the state of its task cycle: the planned shape.
    pub fn on_reference(&mut self, h: &ReferenceHeader, p: &[f64]) {
        let n = h.links as usize;
        if n == 0 || p.len() < n {
            return;
        }
        if self.planned_q.len() != BY_CYCLE * n {
            self.planned_q = vec![0.0; BY_CYCLE * n];
            self.planned_key.fill(None);
        }
        let slot = h.run_cycle.rem_euclid(BY_CYCLE as i64) as usize;
        self.planned_q[slot * n..(slot + 1) * n].copy_from_slice(&p[..n]);
        self.planned_key[slot] = Some(h.run_cycle);
    }

    /// Where in `planned_q` the reference joints of task cycle `run_cycle`
    /// are, if they came and fit an arm of `links` links.
    fn planned_for(&self, run_cycle: i64, links: usize) -> Option<std::ops::Range<usize>> {
        let slot = run_cycle.rem_euclid(BY_CYCLE as i64) as usize;
        let n = self.planned_q.len() / BY_CYCLE;
        (self.planned_key[slot] == Some(run_cycle) && n == links).then(|| slot * n..(slot + 1) * n)
    }

    /// The links whose barrier rows bound, for the drawing of the command's state.
    pub fn on_command(&mut self, h: &CommandHeader) {
        let e = self.entry(h.state_cycle);
        add_links(&mut e.binding, &h.binding_links);
    }

    /// The target of state cycle `cycle` (else the newest), and the links
    /// whose rows bound a command of any state since the last drawing up to
    /// `cycle`.
    fn inputs_for(&self, cycle: u64) -> (Option<Vector2<f64>>, [u64; BINDING_WORDS]) {
        let own = |c: u64| {
            let e = self.by_cycle[(c % BY_CYCLE as u64) as usize];
            (e.key == c + 1).then_some(e)
        };
        let target = own(cycle).and_then(|e| e.target).or(self.target);
        // From the last drawn state itself: its command mostly comes after
        // its drawing (a mask shown twice does no harm).
        let from = self
            .drawn_cycle
            .map_or(cycle, |d| d.max(cycle.saturating_sub(BY_CYCLE as u64 - 1)));
        let mut binding = [0; BINDING_WORDS];
        for e in (from..=cycle).filter_map(own) {
            add_links(&mut binding, &e.binding);
        }
        (target, binding)
    }

    /// A state (header and payload `[q, q̇]`): the world and the arm, each
    /// if it is due, handed to `out` with its channel and wall-clock time.
    pub fn on_state<F>(&mut self, h: &StateHeader, p: &[f64], clock: &WallClock, out: &mut F)
    where
        F: FnMut(Channel, u64, Drawn<'_>),
    {
        let n = (h.links as usize).min(p.len() / 2);
        self.q.clear();
        self.q.extend_from_slice(&p[..n]);
        let ns = h.stamps.state_ns;
        self.pending = Some((h.cycle, h.run_cycle, ns));
        if due(&mut self.next_world_ns, ns, WORLD_PERIOD_NS) {
            let at = clock.at(ns);
            let ts = stamp(at);
            out(
                Channel::SceneWorld,
                at,
                Drawn::Scene(&world_scene(&self.world, ts)),
            );
            let root = transform(ROOT_FRAME, TASK_FRAME, Vector2::zeros(), ts);
            out(Channel::Tf, at, Drawn::Transform(&root));
        }
        if due(&mut self.next_arm_ns, ns, ARM_PERIOD_NS) {
            self.draw_arm(h.cycle, h.run_cycle, ns, clock, out);
        }
    }

    /// At the end: the newest state, if it was not drawn.
    pub fn finish<F>(&mut self, clock: &WallClock, out: &mut F)
    where
        F: FnMut(Channel, u64, Drawn<'_>),
    {
        if let Some((cycle, run_cycle, ns)) = self.pending {
            self.draw_arm(cycle, run_cycle, ns, clock, out);
        }
    }

    fn draw_arm<F>(&mut self, cycle: u64, run_cycle: i64, ns: u64, clock: &WallClock, out: &mut F)
    where
        F: FnMut(Channel, u64, Drawn<'_>),
    {
        self.pending = None;
        let (target, binding) = self.inputs_for(cycle);
        self.drawn_cycle = Some(cycle);
        let Some(arm) = self.world.arm_for(self.q.len()) else {
            return;
        };
        arm.joint_positions_into(&self.q, &mut self.points);
        self.binding.clear();
        let n = self.points.len().saturating_sub(1);
        self.binding.extend((0..n).map(|i| link_bit(&binding, i)));
        let planned = match self.planned_for(run_cycle, n) {
            Some(at) => {
                arm.joint_positions_into(&self.planned_q[at], &mut self.planned_points);
                Some(self.planned_points.as_slice())
            }
            None => None,
        };
        let at = clock.at(ns);
        let ts = stamp(at);
        let pose = ArmPose {
            points: &self.points,
            binding: &self.binding,
            target,
            planned,
        };
        out(
            Channel::SceneArm,
            at,
            Drawn::Scene(&arm_scene(&self.world, &pose, ts)),
        );
        if let Some(&tip) = self.points.last() {
            let t = transform(TASK_FRAME, "tip", tip, ts);
            out(Channel::Tf, at, Drawn::Transform(&t));
        }
        if let Some(target) = target {
            let t = transform(TASK_FRAME, "target", target, ts);
            out(Channel::Tf, at, Drawn::Transform(&t));
        }
        self.drawings += 1;
    }
}

/// `mask |= more`: the links of both link masks.
fn add_links(mask: &mut [u64; BINDING_WORDS], more: &[u64; BINDING_WORDS]) {
    for (w, b) in mask.iter_mut().zip(more) {
        *w |= b;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::draw::BINDING;
    use bus::messages::flags;
    use config::StackConfig;

    /// States 0..count of a 3-link arm at rest, 1 ms apart from 1 s.
    fn states<F>(scene: &mut Scene, count: u64, clock: &WallClock, out: &mut F)
    where
        F: FnMut(Channel, u64, Drawn<'_>),
    {
        let p = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0];
        for i in 0..count {
            let mut h = StateHeader {
                links: 3,
                cycle: i,
                ..Default::default()
            };
            h.stamps.state_ns = 1_000_000_000 + i * 1_000_000;
            scene.on_state(&h, &p, clock, out);
        }
    }

    /// 1 s of states at 1 kHz: the arm drawn every 20 ms of their stamps,
    /// the world once, and at the end the newest state if it was not drawn.
    #[test]
    fn the_arm_at_scene_hz_and_the_world_each_second() {
        let world = World::new(&StackConfig::default(), Some("circle")).expect("circle");
        let mut scene = Scene::new(world);
        let clock = WallClock::new();
        let mut seen: Vec<(Channel, u64)> = Vec::new();
        let mut out = |c: Channel, at: u64, _: Drawn<'_>| seen.push((c, at));
        states(&mut scene, 1000, &clock, &mut out);
        scene.finish(&clock, &mut out);
        let count = |c: Channel| seen.iter().filter(|(x, _)| *x == c).count();
        // Stamps 0, 20, …, 980 ms: 50 drawings, then the last state (999 ms).
        assert_eq!(count(Channel::SceneArm), 51);
        // States 1.3 ms apart: still one drawing each 20 ms step, not one
        // each 20.8 ms (the first state 20 ms after the last drawn).
        let mut next = None;
        let drawn = (0..1000u64)
            .filter(|i| due(&mut next, i * 1_300_000, ARM_PERIOD_NS))
            .count();
        assert_eq!(drawn, 65);
        // After a stall, one drawing, and the grid from there.
        assert!(due(&mut next, 5_000_000_000, ARM_PERIOD_NS));
        assert!(!due(&mut next, 5_010_000_000, ARM_PERIOD_NS));
        assert!(due(&mut next, 5_020_000_000, ARM_PERIOD_NS));
        assert_eq!(count(Channel::SceneWorld), 1);
        // The tip each drawing, the root once (no target yet).
        assert_eq!(count(Channel::Tf), 52);
        assert_eq!(scene.drawings, 51);
    }

    /// A burst as an observer drains it: the tracking of 100 states (each
    /// its own target) and their commands, then the states. Each drawing's
    /// target is its own state's, not the newest.
    #[test]
    fn a_drained_burst_draws_each_state_with_its_own_inputs() {
        let world = World::new(&StackConfig::default(), Some("circle")).expect("circle");
        let mut scene = Scene::new(world);
        let clock = WallClock::new();
        for i in 0..100u64 {
            let m = TrackingMsg {
                cycle: i,
                target: [i as f64, 0.0],
                ..Default::default()
            };
            scene.on_tracking(&m);
            let c = CommandHeader {
                state_cycle: i,
                ..Default::default()
            };
            scene.on_command(&c);
        }
        let mut targets: Vec<f64> = Vec::new();
        let mut out = |_: Channel, _: u64, d: Drawn<'_>| {
            if let Drawn::Transform(t) = d {
                if t.child_frame_id == "target" {
                    targets.push(t.translation.as_ref().map_or(f64::NAN, |v| v.x));
                }
            }
        };
        states(&mut scene, 100, &clock, &mut out);
        // States 0, 20, 40, 60, 80 drawn (every 20 ms), each with its target.
        assert_eq!(targets, [0.0, 20.0, 40.0, 60.0, 80.0]);
    }

    /// A link is drawn binding where a command since the last drawing said
    /// its row bound, and only there: a QP that ran with no binding row
    /// (a joint-limit row shaped it) colours nothing.
    #[test]
    fn a_link_binds_where_a_command_said_its_row_bound() {
        let world = World::new(&StackConfig::default(), Some("circle")).expect("circle");
        let mut scene = Scene::new(world);
        let clock = WallClock::new();
        let mut bound = CommandHeader {
            state_cycle: 5,
            flags: flags::QP_ACTIVE,
            binding_rows: 1,
            ..Default::default()
        };
        bound.binding_links[0] = 1 << 1;
        scene.on_command(&bound);
        scene.on_command(&CommandHeader {
            state_cycle: 30,
            flags: flags::QP_ACTIVE,
            ..Default::default()
        });
        let mut drawn: Vec<Vec<bool>> = Vec::new();
        let mut out = |c: Channel, _: u64, d: Drawn<'_>| {
            if let (Channel::SceneArm, Drawn::Scene(s)) = (c, d) {
                let colors = &s.entities[0].lines[0].colors;
                drawn.push(colors.iter().step_by(2).map(|&c| c == BINDING).collect());
            }
        };
        states(&mut scene, 60, &clock, &mut out);
        // Drawn at states 0, 20 (cycles 1–20: link 1's row bound at 5) and 40.
        assert_eq!(
            drawn,
            [
                vec![false, false, false],
                vec![false, true, false],
                vec![false, false, false]
            ]
        );
    }

    /// The command of a drawn state mostly comes after its drawing: the next
    /// drawing shows its rows.
    #[test]
    fn a_command_after_its_states_drawing_shows_in_the_next() {
        let world = World::new(&StackConfig::default(), Some("circle")).expect("circle");
        let mut scene = Scene::new(world);
        let clock = WallClock::new();
        let mut drawn: Vec<Vec<bool>> = Vec::new();
        let mut out = |c: Channel, _: u64, d: Drawn<'_>| {
            if let (Channel::SceneArm, Drawn::Scene(s)) = (c, d) {
                let colors = &s.entities[0].lines[0].colors;
                drawn.push(colors.iter().step_by(2).map(|&c| c == BINDING).collect());
            }
        };
        let p = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0];
        for i in 0..=40u64 {
            let mut h = StateHeader {
                links: 3,
                cycle: i,
                ..Default::default()
            };
            h.stamps.state_ns = 1_000_000_000 + i * 1_000_000;
            scene.on_state(&h, &p, &clock, &mut out);
            if i == 20 {
                let mut c = CommandHeader {
                    state_cycle: 20,
                    binding_rows: 1,
                    ..Default::default()
                };
                c.binding_links[0] = 1;
                scene.on_command(&c);
            }
        }
        // Drawn at 0, 20 (before its command came) and 40.
        assert_eq!(drawn.len(), 3);
        assert_eq!(drawn[1], [false, false, false]);
        assert_eq!(drawn[2], [true, false, false]);
    }

    /// The planned shape is the IK's reference arm of the drawn state's own
    /// task cycle, and only where that reference came.
    #[test]
    fn the_planned_shape_is_the_reference_of_the_states_task_cycle() {
        let world = World::new(&StackConfig::default(), Some("circle")).expect("circle");
        let mut scene = Scene::new(world);
        let clock = WallClock::new();
        let reference = ReferenceHeader {
            run_cycle: 20,
            links: 3,
            ..Default::default()
        };
        let q_ref = [0.5, -0.25, 0.125];
        let mut p = q_ref.to_vec();
        p.extend([0.0; 6]);
        scene.on_reference(&reference, &p);
        let mut planned: Vec<Vec<(f64, f64)>> = Vec::new();
        let mut out = |c: Channel, _: u64, d: Drawn<'_>| {
            if let (Channel::SceneArm, Drawn::Scene(s)) = (c, d) {
                let e = s
                    .entities
                    .iter()
                    .find(|e| e.id == "planned")
                    .expect("planned");
                planned.push(
                    e.lines
                        .iter()
                        .flat_map(|l| l.points.iter().map(|p| (p.x, p.y)))
                        .collect(),
                );
            }
        };
        let q = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0];
        for i in 0..=40u64 {
            let mut h = StateHeader {
                links: 3,
                cycle: i,
                run_cycle: i as i64,
                ..Default::default()
            };
            h.stamps.state_ns = 1_000_000_000 + i * 1_000_000;
            scene.on_state(&h, &q, &clock, &mut out);
        }
        // Drawn at 0, 20 and 40: only 20 had its reference.
        assert_eq!(planned.len(), 3);
        assert!(planned[0].is_empty() && planned[2].is_empty());
        let mut want = Vec::new();
        kinematics::Arm::new(3, 1.0)
            .unwrap()
            .joint_positions_into(&q_ref, &mut want);
        assert_eq!(planned[1].len(), 4);
        for (got, w) in planned[1].iter().zip(&want) {
            assert!((got.0 - w.x).abs() < 1e-12 && (got.1 - w.y).abs() < 1e-12);
        }
    }
}
