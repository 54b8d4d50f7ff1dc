//! The bench's copy-forward floor as an IK plugin: the setpoint's tip
//! position into q_ref's first two joints, zeros elsewhere, no solve. A
//! pipeline of copy-forward stages measures what the transport and the
//! runtime cost alone (`polyarm bench`); its references are not joint
//! angles, so it runs only beside the floor's arm_sim (the input guard
//! refuses any other).

use crate::calculator::Setpoint;
use crate::error::IkError;
use crate::plugin::IkPlugin;
use kinematics::Arm;

/// The floor's "IK": copies its input forward.
#[derive(Debug, Clone, Copy, Default)]
pub struct CopyForward;

impl CopyForward {
    /// The floor for any arm (the signature of a plugin's maker).
    pub fn new(_: &Arm) -> Self {
        CopyForward
    }
}

impl IkPlugin for CopyForward {
    const NAME: &'static str = "copy";
    const CODE: u32 = 3;

    fn reset(&mut self, _: &[f64]) {}

    fn solve(
        &mut self,
        setpoint: &Setpoint,
        _elapsed: f64,
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) -> Result<(), IkError> {
        q.fill(0.0);
        qd.fill(0.0);
        qdd.fill(0.0);
        q[0] = setpoint.position.x;
        q[1] = setpoint.position.y;
        Ok(())
    }
}
