//! Calibration end to end: the LeRobot-style routine against the emulator,
//! the file it writes, mirrored joints, and the refusal to move uncalibrated.

#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use backend_serial::calibration::{Calibration, CalibrationOperator, CalibrationStep};
use backend_serial::emulator::Emulator;
use robot_interface::{ErrorKind, GripperCommand, JointPositions, MotionOptions, RobotInterface};

use common::*;

/// A scripted person: puts the joints in the middle pose, then walks them
/// through a list of poses, one per sample.
struct Script<'a> {
    emu: &'a Emulator,
    ids: Vec<u8>,
    middle: Vec<i32>,
    poses: Vec<Vec<i32>>,
    steps: Vec<CalibrationStep>,
}

#[async_trait::async_trait]
impl CalibrationOperator for Script<'_> {
    async fn instruct(&mut self, step: CalibrationStep) {
        self.steps.push(step);
        if step == CalibrationStep::MoveToMiddle {
            for (&id, &t) in self.ids.iter().zip(&self.middle) {
                self.emu.set_ticks(id, t);
            }
        }
    }

    async fn sweep_done(&mut self, _ranges: &[(i32, i32)]) -> bool {
        match self.poses.pop() {
            Some(p) => {
                for (&id, &t) in self.ids.iter().zip(&p) {
                    self.emu.set_ticks(id, t);
                }
                false
            }
            None => true,
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_routine_records_middle_pose_and_ranges_saves_them_and_a_new_arm_loads_them() {
    let dir = temp_dir("routine");
    let path = dir.join("so101.calibration.toml");
    let settings = so101_toml(Some(&path), "");
    let arm = arm(&settings);
    assert!(!arm.is_calibrated());
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    let ids = vec![1, 2, 3, 4, 5, 6];
    let middle = vec![2100, 1990, 2048, 2200, 2048, 2500];
    let mut script = Script {
        emu,
        ids: ids.clone(),
        middle: middle.clone(),
        // Taken from the end: out to one side, the other, back to the middle.
        poses: vec![
            vec![2100, 1990, 2048, 2200, 2048, 2500],
            vec![3300, 3000, 2900, 3100, 3800, 3100],
            vec![900, 1000, 1100, 1200, 300, 2000],
        ],
        steps: Vec::new(),
    };
    let cal = arm
        .calibrate(&mut script, Duration::from_secs(10))
        .await
        .unwrap();
    assert_eq!(
        script.steps,
        vec![CalibrationStep::MoveToMiddle, CalibrationStep::SweepRanges]
    );
    assert_eq!(cal.joints[0].homing_offset, 52);
    assert_eq!(cal.joints[1].homing_offset, -58);
    assert_eq!(
        (cal.joints[0].range_min, cal.joints[0].range_max),
        (900, 3300)
    );
    assert_eq!(
        (cal.joints[4].range_min, cal.joints[4].range_max),
        (300, 3800)
    );
    let g = cal.gripper.clone().unwrap();
    assert_eq!((g.closed, g.open), (2000, 3100));
    assert!(arm.is_calibrated());
    // Torque is back on, holding where the person left the arm.
    assert!(emu.servos().iter().all(|s| s.torque && s.goal == s.ticks));
    // The middle pose reads as zero.
    let q = arm.get_joint_positions().await.unwrap();
    assert!(q.max_abs_diff(&JointPositions::zeros(5)) < 1e-9, "{q:?}");
    // Saved; a new arm from the same settings loads it.
    assert_eq!(Calibration::load(&path).unwrap(), cal);
    arm.disconnect().await.unwrap();
    let again = common::arm(&settings);
    assert!(again.is_calibrated());
    assert_eq!(again.calibration(), cal);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_joint_left_out_of_the_sweep_fails_the_routine_by_name() {
    let dir = temp_dir("unswept");
    let path = dir.join("omx.calibration.toml");
    let arm = arm(&omx_toml(Some(&path), ""));
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    let mut script = Script {
        emu,
        ids: vec![11, 12, 13, 14, 15],
        middle: vec![2048; 5],
        // joint3 never moves.
        poses: vec![
            vec![1000, 1000, 2048, 1000, 1500],
            vec![3000, 3000, 2050, 3000, 2600],
        ],
        steps: Vec::new(),
    };
    let err = arm
        .calibrate(&mut script, Duration::from_secs(10))
        .await
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Configuration);
    assert!(err.to_string().contains("joint3"), "{err}");
    assert!(!err.to_string().contains("joint1"), "{err}");
    assert!(!path.exists(), "nothing saved");
    assert!(!arm.is_calibrated());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mirrored_joint_moves_its_servo_the_other_way_and_reads_back_the_same_angle() {
    let dir = temp_dir("mirrored");
    let arm = so101(&dir, "");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    let opts = MotionOptions {
        timeout: Duration::from_secs(10),
        ..MotionOptions::full_speed()
    };
    // wrist_flex (servo 4) is mirrored, shoulder_pan (servo 1) is not.
    let t = JointPositions::new(vec![0.3, 0.0, 0.0, 0.3, 0.0]).unwrap();
    assert!(arm.move_joints(&t, &opts).await.unwrap().reached);
    let (s1, s4) = (emu.servo(1).unwrap(), emu.servo(4).unwrap());
    assert!(s1.ticks > 2048 && s4.ticks < 2048, "{s1:?} {s4:?}");
    assert_eq!(s1.ticks - 2048, 2048 - s4.ticks);
    let q = arm.get_joint_positions().await.unwrap();
    assert!(
        (q[0] - 0.3).abs() < 1e-3 && (q[3] - 0.3).abs() < 1e-3,
        "{q:?}"
    );
    // The homing offset of elbow_flex: its zero is tick 2148.
    assert_eq!(emu.servo(3).unwrap().ticks, 2148);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_uncalibrated_arm_refuses_to_move_unless_explicitly_allowed() {
    let dir = temp_dir("uncalibrated");
    let path = dir.join("none-yet.toml");
    let arm = arm(&so101_toml(Some(&path), ""));
    arm.connect().await.unwrap();
    let before = arm.emulator().unwrap().stats().instructions;
    let t = JointPositions::new(vec![0.1, 0.0, 0.0, 0.0, 0.0]).unwrap();
    let opts = MotionOptions {
        timeout: Duration::from_secs(10),
        ..MotionOptions::full_speed()
    };
    let e = arm.move_joints(&t, &opts).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Configuration);
    assert!(
        e.to_string().contains("not calibrated") && e.to_string().contains("allow_uncalibrated"),
        "{e}"
    );
    assert_eq!(
        arm.servo_joints(&t).await.unwrap_err().kind(),
        ErrorKind::Configuration
    );
    let g = arm.control_gripper(GripperCommand::Open).await.unwrap_err();
    assert_eq!(g.kind(), ErrorKind::Configuration);
    assert_eq!(
        arm.emulator().unwrap().stats().instructions,
        before,
        "nothing moved"
    );
    // Reading is fine; moving needs the explicit permission.
    arm.get_joint_state().await.unwrap();
    arm.set_allow_uncalibrated(true);
    assert!(arm.move_joints(&t, &opts).await.unwrap().reached);
    // And from the config.
    let allowed = common::arm(&so101_toml(None, "allow_uncalibrated = true"));
    allowed.connect().await.unwrap();
    assert!(allowed.move_joints(&t, &opts).await.unwrap().reached);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_calibration_file_for_another_arm_is_refused_naming_the_file() {
    let dir = temp_dir("wrong-file");
    let path = dir.join("wrong.toml");
    omx_calibration().save(&path).unwrap();
    let t: toml::Table = toml::from_str(&so101_toml(Some(&path), "")).unwrap();
    let err = backend_serial::ServoArm::from_config(&t, std::path::Path::new(".")).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Configuration);
    assert!(err.to_string().contains("wrong.toml"), "{err}");
}
