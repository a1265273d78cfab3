//! The arms this backend knows by name: their joints and limits, built in
//! code with [`ArmModel::new`].
//!
//! Limits are CHOSEN, not published: position limits keep clear of the end
//! stops of a typical build; speeds and accelerations are well below what
//! the servos can do (an STS3215 turns at about 4.7 rad/s unloaded at 7.4 V,
//! an XM430-W350 at about 4.8 rad/s at 12 V).

use robot_interface::{ArmModel, GripperSpec, JointSpec, Result, RobotError};

/// The names [`arm_model`] knows.
pub const ARMS: [&str; 2] = ["so101", "omx"];

/// The SO-101 (and SO-100) arm: five STS3215 joints and an STS3215 gripper,
/// with LeRobot's joint names.
pub fn so101() -> ArmModel {
    let (v, a) = (3.0, 10.0);
    let joints = vec![
        JointSpec::revolute("shoulder_pan", -1.9, 1.9, v, a, 2.9),
        JointSpec::revolute("shoulder_lift", -1.75, 1.75, v, a, 2.9),
        JointSpec::revolute("elbow_flex", -1.7, 1.7, v, a, 2.9),
        JointSpec::revolute("wrist_flex", -1.65, 1.65, v, a, 2.9),
        JointSpec::revolute("wrist_roll", -2.7, 2.7, v, a, 2.9),
    ];
    #[allow(clippy::expect_used)]
    ArmModel::new("so101", joints)
        .expect("the built-in SO-101 model is valid")
        .with_gripper(GripperSpec {
            joints: vec!["gripper".into()],
            max_width: 0.07,
            max_force: 20.0,
            max_speed: 0.1,
        })
}

/// An OpenMANIPULATOR-X-style arm: four XM430-W350 joints and an XM430-W350
/// gripper (five Dynamixel X servos, ids 11 to 15 as ROBOTIS ships them).
pub fn omx() -> ArmModel {
    let (v, a) = (2.5, 8.0);
    let joints = vec![
        JointSpec::revolute("joint1", -2.8, 2.8, v, a, 4.1),
        JointSpec::revolute("joint2", -2.0, 1.55, v, a, 4.1),
        JointSpec::revolute("joint3", -1.55, 1.5, v, a, 4.1),
        JointSpec::revolute("joint4", -1.75, 2.0, v, a, 4.1),
    ];
    #[allow(clippy::expect_used)]
    ArmModel::new("omx", joints)
        .expect("the built-in OMX model is valid")
        .with_gripper(GripperSpec {
            joints: vec!["gripper".into()],
            max_width: 0.06,
            max_force: 30.0,
            max_speed: 0.08,
        })
}

/// The built-in arm called `name`.
///
/// # Errors
/// [`RobotError::Configuration`] listing the known names.
pub fn arm_model(name: &str) -> Result<ArmModel> {
    match name {
        "so101" | "so100" => Ok(so101()),
        "omx" | "openmanipulator-x" => Ok(omx()),
        other => Err(RobotError::config(
            "[serial] arm",
            format!(
                "unknown arm `{other}`; expected one of: {}",
                ARMS.join(", ")
            ),
        )),
    }
}
