//! A custom IK process in a few dozen lines: implement [`IkPlugin`], hand it
//! to [`run_plugin`], and the runtime does the rest (ports, config handshake,
//! task order, re-sends, the restart after a gap, DONE, the report).
//!
//! This one is a damped least-squares IK with J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹: from its
//! last reference it takes one Newton step to the tip target,
//! q ← q + J⁺(x_ref − x(q)), then q̇_ref = J⁺ẋ_ref. Swap it in live for the
//! running IK, with the stack's config (the run folder's `stack.toml`):
//!
//! ```sh
//! cargo run --release --example custom_ik -- --namespace main --config runs/<run>/stack.toml
//! ```

use clap::Parser;
use ik::node::run_plugin;
use ik::{IkError, IkPlugin, Setpoint};
use kinematics::Arm;

/// λ², m²: keeps the step finite at a singularity.
const DAMPING: f64 = 1e-8;

struct DampedRate {
    arm: Arm,
    q: Vec<f64>,
    qd: Vec<f64>,
    jx: Vec<f64>,
    jy: Vec<f64>,
}

impl IkPlugin for DampedRate {
    const NAME: &'static str = "custom-damped-rate";
    const CODE: u32 = 100;

    fn reset(&mut self, measured_joints: &[f64]) {
        self.q.copy_from_slice(measured_joints);
        self.qd.fill(0.0);
    }

    fn solve(
        &mut self,
        sp: &Setpoint,
        elapsed: f64,
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) -> Result<(), IkError> {
        // One Newton step to the target, then the rates at the new joints.
        let step = sp.position - self.arm.tip(&self.q);
        self.apply_pinv(step.x, step.y, q);
        for (a, d) in self.q.iter_mut().zip(q.iter()) {
            *a += d;
        }
        self.apply_pinv(sp.velocity.x, sp.velocity.y, qd);
        for i in 0..q.len() {
            qdd[i] = (qd[i] - self.qd[i]) / elapsed;
        }
        self.qd.copy_from_slice(qd);
        q.copy_from_slice(&self.q);
        Ok(())
    }
}

impl DampedRate {
    /// out = J⁺(q)·(vx, vy), with J at the plugin's own joints.
    fn apply_pinv(&mut self, vx: f64, vy: f64, out: &mut [f64]) {
        self.arm.jacobian_into(&self.q, &mut self.jx, &mut self.jy);
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let (a, b, c) = (
            dot(&self.jx, &self.jx) + DAMPING,
            dot(&self.jx, &self.jy),
            dot(&self.jy, &self.jy) + DAMPING,
        );
        let det = a * c - b * b;
        let (wx, wy) = ((c * vx - b * vy) / det, (a * vy - b * vx) / det);
        for i in 0..out.len() {
            out[i] = self.jx[i] * wx + self.jy[i] * wy;
        }
    }
}

/// `custom_ik` + the arguments every process takes (`--namespace`, `--set`, …).
#[derive(Parser)]
struct Args {
    #[command(flatten)]
    common: bus::node::CommonArgs,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    bus::node::exit_code(run_plugin(args.common, |arm| DampedRate {
        arm: *arm,
        q: vec![0.0; arm.links()],
        qd: vec![0.0; arm.links()],
        jx: vec![0.0; arm.links()],
        jy: vec![0.0; arm.links()],
    }))
}
