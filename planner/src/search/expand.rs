//! The children of a configuration: the final line, rotate then extend,
//! shrink, and advance along the line.

use std::f64::consts::PI;

use kinematics::{Order, ShapeParams};
use nalgebra::Vector2;
use scene::StageSpec;

use super::queue::Node;
use super::Searcher;

impl Searcher<'_> {
    /// Every child of `node` whose end pose is clear, in this order: the
    /// final line, rotate then extend, shrink, advance along the line. Stages
    /// get the duration `d` (None: derived); `l` is the link length.
    pub(super) fn expand(
        &mut self,
        node: &Node,
        goal: Vector2<f64>,
        d: Option<f64>,
        l: f64,
    ) -> Vec<Node> {
        let mut out = Vec::new();
        let s = node.structure;
        self.final_line(node, goal, d, &mut out);
        if s.line_links() == 0 && !node.shaped {
            self.rotate_then_extend(node, goal, d, &mut out);
        }
        if s.arc_links() >= 3 {
            self.shrinks(node, goal, d, l, &mut out);
        }
        if s.line_links() > 0 {
            self.advances(node, goal, d, l, &mut out);
        }
        out
    }

    /// The final line, from anywhere.
    fn final_line(&mut self, node: &Node, goal: Vector2<f64>, d: Option<f64>, out: &mut Vec<Node>) {
        let (s, p) = (node.structure, node.params);
        if let Some((end, c)) = self.pose_at(s, goal, p.line_angle) {
            if c >= self.clearance {
                let stage = StageSpec::Line {
                    target: [goal.x, goal.y],
                    duration: d,
                    profile: None,
                };
                out.push(self.child(node, vec![stage], s, end, goal, node.shaped));
            }
        }
    }

    /// A pure arc not shaped yet: rotate, then extend, to every (α, θ_rm) of
    /// the grid whose end and middle poses are clear.
    fn rotate_then_extend(
        &mut self,
        node: &Node,
        goal: Vector2<f64>,
        d: Option<f64>,
        out: &mut Vec<Node>,
    ) {
        let (s, p) = (node.structure, node.params);
        for ai in 0..19 {
            let alpha = -0.9 + 0.1 * ai as f64;
            for ri in 0..36 {
                let theta = p.rotation + (ri as f64 * 10.0).to_radians();
                let theta = kinematics::unwrap_angle(theta, p.rotation);
                let end = ShapeParams::new(alpha, theta, p.line_angle);
                let mid = ShapeParams::new(p.extension, theta, p.line_angle);
                if self.pose_clearance(s, &end) < self.clearance
                    || self.pose_clearance(s, &mid) < self.clearance
                {
                    continue;
                }
                let mut stages = Vec::new();
                if ri != 0 {
                    stages.push(StageSpec::Shape {
                        extension: None,
                        rotation: Some(theta),
                        line_angle: None,
                        duration: d,
                        profile: None,
                    });
                }
                if (alpha - p.extension).abs() > 1e-9 {
                    stages.push(StageSpec::Shape {
                        extension: Some(alpha),
                        rotation: None,
                        line_angle: None,
                        duration: d,
                        profile: None,
                    });
                }
                if !stages.is_empty() {
                    out.push(self.child(node, stages, s, end, goal, true));
                }
            }
        }
    }

    /// Shrink by one arc link, in every order allowed; a pure arc also picks
    /// the new line's direction from a 5° grid.
    fn shrinks(
        &mut self,
        node: &Node,
        goal: Vector2<f64>,
        d: Option<f64>,
        l: f64,
        out: &mut Vec<Node>,
    ) {
        let (s, p) = (node.structure, node.params);
        let pure = s.line_links() == 0;
        let angles: Vec<f64> = if pure {
            (0..72)
                .map(|i| (i as f64 * 5.0).to_radians() - PI)
                .collect()
        } else {
            vec![p.line_angle]
        };
        for &order in self.shrink_orders(s) {
            for &a in &angles {
                let mut from = p;
                from.line_angle = a;
                let Ok(change) = kinematics::StructureChange::shrink_to(l, s, from, order) else {
                    continue;
                };
                let (to_s, to_p) = (change.to_structure(), change.to_params());
                if self.pose_clearance(to_s, &to_p) < self.clearance {
                    continue;
                }
                let stage = StageSpec::Shrink {
                    line_angle: pure.then_some(a),
                    line_first: pure && order == Order::LineFirst,
                    duration: d,
                    profile: None,
                };
                out.push(self.child(node, vec![stage], to_s, to_p, goal, true));
            }
        }
    }

    /// Advance the tip along θ_rk by 0.5 … 3 link lengths.
    fn advances(
        &mut self,
        node: &Node,
        goal: Vector2<f64>,
        d: Option<f64>,
        l: f64,
        out: &mut Vec<Node>,
    ) {
        let (s, p) = (node.structure, node.params);
        let dir = Vector2::new(p.line_angle.cos(), p.line_angle.sin());
        for step in [0.5, 1.0, 1.5, 2.0, 2.5, 3.0] {
            let target = node.tip + dir * step * l;
            let Some((end, c)) = self.pose_at(s, target, p.line_angle) else {
                continue;
            };
            if c < self.clearance {
                continue;
            }
            let stage = StageSpec::Line {
                target: [target.x, target.y],
                duration: d,
                profile: None,
            };
            out.push(self.child(node, vec![stage], s, end, goal, true));
        }
    }
}
