//! End-to-end: `ServoArm` over a pty to the servo-bus emulator, for an
//! SO-101 (Feetech STS) and an OMX-style arm (Dynamixel X).

#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use backend_serial::emulator::ServoSnapshot;
use robot_interface::{
    ErrorKind, GripperCommand, JointPositions, Mode, MotionOptions, RobotInterface,
};

use common::*;

fn fast() -> MotionOptions {
    MotionOptions {
        timeout: Duration::from_secs(10),
        ..MotionOptions::full_speed()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn so101_connects_enables_torque_and_moves_to_a_target() {
    let dir = temp_dir("so101-move");
    let arm = so101(&dir, "");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    assert!(
        emu.servos().iter().all(|s| s.torque),
        "torque on after connect"
    );
    let q0 = arm.get_joint_positions().await.unwrap();
    assert!(q0.max_abs_diff(&JointPositions::zeros(5)) < 2e-3, "{q0:?}");
    let target = arm
        .model()
        .positions(vec![0.3, -0.4, 0.5, 0.6, -0.2])
        .unwrap();
    let out = arm.move_joints(&target, &fast()).await.unwrap();
    assert!(out.reached, "{out:?}");
    let q = arm.get_joint_positions().await.unwrap();
    assert!(q.max_abs_diff(&target) < 1e-3, "{q:?}");
    // wrist_flex is mirrored: +0.6 rad is below its zero tick.
    let wrist = emu.servo(4).unwrap();
    assert!(wrist.ticks < 2048, "{wrist:?}");
    arm.disconnect().await.unwrap();
    assert!(
        emu.servos().iter().all(|s| !s.torque),
        "torque off after disconnect"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn omx_moves_with_profiles_that_bring_every_joint_in_together() {
    let dir = temp_dir("omx-move");
    let arm = omx(&dir, "");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    let target = arm.model().positions(vec![0.8, 0.2, -0.2, 0.0]).unwrap();
    let out = arm.move_joints(&target, &fast()).await.unwrap();
    assert!(out.reached);
    let s: Vec<ServoSnapshot> = emu.servos();
    // joint1 travels 4x as far as joint2: 4x the profile velocity.
    let (v1, v2) = (s[0].profile_velocity as f64, s[1].profile_velocity as f64);
    assert!((v1 / v2 - 4.0).abs() < 0.2, "{v1} {v2}");
    // joint4 did not move and its goal is where it was.
    assert_eq!(s[3].goal, 2048);
    arm.disconnect().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_servo_is_named_at_connect() {
    let dir = temp_dir("missing");
    let path = dir.join("so101.calibration.toml");
    so101_calibration().save(&path).unwrap();
    let settings = so101_toml(Some(&path), "[emulator]\nmissing_ids = [3, 6]");
    let arm = arm(&settings);
    let err = arm.connect().await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
    let msg = err.to_string();
    assert!(msg.contains("servo 3 (joint elbow_flex)"), "{msg}");
    assert!(msg.contains("servo 6 (gripper)"), "{msg}");
    assert!(!msg.contains("servo 1 "), "{msg}");
    assert!(!arm.status().await.unwrap().connected);
    // Nothing was enabled on the servos that did answer.
    assert!(arm.emulator().unwrap().servos().iter().all(|s| !s.torque));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_servo_stream_is_one_sync_write_and_one_sync_read_per_set_point() {
    let dir = temp_dir("stream");
    let arm = omx(&dir, "");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    let before = emu.stats().instructions;
    let retries_before = arm.bus_stats().await.unwrap().retries;
    let mut q = vec![0.0; 4];
    for k in 1..=20 {
        q[0] = 0.004 * k as f64;
        arm.servo_joints(&JointPositions::new(q.clone()).unwrap())
            .await
            .unwrap();
    }
    assert_eq!(arm.status().await.unwrap().mode, Mode::Servoing);
    // 20 cycles of (sync write + sync read), one profile write at the start,
    // and the status read just now.
    // (A retry on a loaded machine re-sends a sync read: not counted.)
    let retried = arm.bus_stats().await.unwrap().retries - retries_before;
    let n = emu.stats().instructions - before - retried;
    assert_eq!(n, 20 * 2 + 1 + 1, "{n}");
    assert!(wait_until(
        || emu.servo(11).unwrap().goal == emu.servo(11).unwrap().ticks
    ));
    let q_now = arm.get_joint_positions().await.unwrap();
    assert!((q_now[0] - 0.08).abs() < 2e-3, "{q_now:?}");
    arm.stop().await.unwrap();
    assert_eq!(arm.status().await.unwrap().mode, Mode::Stopped);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dynamixel_gripper_holds_an_object_with_bounded_current() {
    let dir = temp_dir("omx-grip");
    let arm = omx(&dir, "gripper_current_ma = 400");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    let g = emu.servo(15).unwrap();
    assert_eq!(g.mode, 5, "current-based position mode");
    let open = arm.control_gripper(GripperCommand::Open).await.unwrap();
    assert!(
        (open.width - 0.06).abs() < 1e-3 && !open.holding,
        "{open:?}"
    );
    let empty = arm
        .control_gripper(GripperCommand::Close { force: 15.0 })
        .await
        .unwrap();
    assert!(empty.width < 1e-3 && !empty.holding, "{empty:?}");
    arm.control_gripper(GripperCommand::Open).await.unwrap();
    // An object 30 mm wide: between open (1900) and closed (2900).
    emu.place_object(15, Some(2400));
    emu.reset_peak_current();
    let held = arm
        .control_gripper(GripperCommand::Close { force: 15.0 })
        .await
        .unwrap();
    assert!(held.holding, "{held:?}");
    assert!((held.width - 0.03).abs() < 1e-3, "{held:?}");
    // Half of 400 mA, in 2.69 mA units.
    let limit = (200.0_f64 / 2.69).round() as i32;
    let s = emu.servo(15).unwrap();
    assert!(
        s.peak_current <= limit && s.current.abs() == limit,
        "{s:?} limit {limit}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_feetech_gripper_holds_with_a_bounded_torque_and_reports_it_from_position_and_load() {
    let dir = temp_dir("so101-grip");
    let arm = so101(&dir, "");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    arm.control_gripper(GripperCommand::Open).await.unwrap();
    emu.place_object(6, Some(2500));
    emu.reset_peak_current();
    let held = arm
        .control_gripper(GripperCommand::Close { force: 10.0 })
        .await
        .unwrap();
    assert!(held.holding, "{held:?}");
    assert!((held.width - 0.035).abs() < 1e-3, "{held:?}");
    // 10 N of the gripper's 20 N: a torque limit of 50 %, and the load stays under it.
    let s = emu.servo(6).unwrap();
    assert!(s.peak_current <= 500 && s.current.abs() == 500, "{s:?}");
    emu.place_object(6, None);
    let open = arm.control_gripper(GripperCommand::Open).await.unwrap();
    assert!(!open.holding);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_targets_never_reach_the_bus() {
    let dir = temp_dir("bad");
    let arm = so101(&dir, "");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    let before = emu.stats().instructions;
    let opts = fast();
    // Out of the joint limits.
    let far = JointPositions::new(vec![0.0, 0.0, 2.5, 0.0, 0.0]).unwrap();
    let e = arm.move_joints(&far, &opts).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::LimitViolation);
    assert!(e.to_string().contains("elbow_flex"), "{e}");
    // Inside the joint limits, outside the calibrated tick range.
    let mut cal = so101_calibration();
    cal.joints[0].range_max = 2100;
    arm.set_calibration(cal).unwrap();
    let past = JointPositions::new(vec![0.5, 0.0, 0.0, 0.0, 0.0]).unwrap();
    let e = arm.servo_joints(&past).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::LimitViolation);
    assert!(
        e.to_string().contains("shoulder_pan") && e.to_string().contains("calibrated"),
        "{e}"
    );
    // Wrong length; bad options.
    let e = arm
        .move_joints(&JointPositions::zeros(4), &opts)
        .await
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidCommand);
    let bad = MotionOptions {
        velocity_scale: f64::NAN,
        ..fast()
    };
    let e = arm
        .move_joints(&JointPositions::zeros(5), &bad)
        .await
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidCommand);
    // A NaN width or an excessive force.
    let e = arm
        .control_gripper(GripperCommand::Width {
            width: f64::NAN,
            force: 5.0,
        })
        .await
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::LimitViolation);
    let e = arm
        .control_gripper(GripperCommand::Close { force: 1e3 })
        .await
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::LimitViolation);
    assert_eq!(emu.stats().instructions, before, "nothing was sent");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn emergency_stop_holds_and_latches_until_reset() {
    let dir = temp_dir("estop");
    let arm = so101(&dir, "");
    arm.connect().await.unwrap();
    arm.emergency_stop().await.unwrap();
    let t = JointPositions::new(vec![0.1, 0.0, 0.0, 0.0, 0.0]).unwrap();
    let e = arm.move_joints(&t, &fast()).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::EmergencyStopped);
    assert_eq!(arm.status().await.unwrap().mode, Mode::EmergencyStopped);
    assert!(
        arm.emulator().unwrap().servos().iter().all(|s| s.torque),
        "holds with torque on"
    );
    // Reconnecting does not clear the latch; reset() does.
    arm.disconnect().await.unwrap();
    arm.connect().await.unwrap();
    let e = arm.move_joints(&t, &fast()).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::EmergencyStopped);
    arm.reset().await.unwrap();
    assert!(arm.move_joints(&t, &fast()).await.unwrap().reached);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn commands_before_connect_are_refused() {
    let arm = arm(&so101_toml(None, "allow_uncalibrated = true"));
    let e = arm.get_joint_state().await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotConnected);
    let e = arm
        .servo_joints(&JointPositions::zeros(5))
        .await
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotConnected);
    let e = arm.get_camera_image().await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_ends_a_motion_in_progress_and_the_arm_holds() {
    let dir = temp_dir("stop");
    let arm = omx(&dir, "");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    let far = JointPositions::new(vec![2.0, 0.0, 0.0, 0.0]).unwrap();
    let slow = MotionOptions {
        velocity_scale: 0.2,
        ..fast()
    };
    let stopper = async {
        while emu.servo(11).unwrap().velocity == 0.0 {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        arm.stop().await.unwrap();
    };
    let (out, ()) = tokio::join!(arm.move_joints(&far, &slow), stopper);
    let out = out.unwrap();
    assert!(!out.reached, "{out:?}");
    assert!(wait_until(|| {
        let s = emu.servo(11).unwrap();
        s.velocity == 0.0 && s.goal == s.ticks
    }));
    let q = arm.get_joint_positions().await.unwrap();
    assert!(q[0] < 1.9, "{q:?}");
    assert_eq!(arm.status().await.unwrap().mode, Mode::Stopped);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_emergency_stop_during_a_motion_ends_it() {
    let dir = temp_dir("estop-motion");
    let arm = so101(&dir, "");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    let far = JointPositions::new(vec![1.5, 0.0, 0.0, 0.0, 0.0]).unwrap();
    let slow = MotionOptions {
        velocity_scale: 0.2,
        ..fast()
    };
    let stopper = async {
        while emu.servo(1).unwrap().velocity == 0.0 {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        arm.emergency_stop().await.unwrap();
    };
    let (out, ()) = tokio::join!(arm.move_joints(&far, &slow), stopper);
    assert_eq!(out.unwrap_err().kind(), ErrorKind::EmergencyStopped);
    assert!(wait_until(|| emu.servo(1).unwrap().velocity == 0.0));
    assert!(emu.servo(1).unwrap().torque);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_blocked_joint_times_out_naming_it_and_the_arm_holds() {
    let dir = temp_dir("blocked");
    let arm = so101(&dir, "");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    // Something in the way of elbow_flex (zero at tick 2148) at tick 2300.
    emu.place_object(3, Some(2300));
    let t = JointPositions::new(vec![0.2, 0.0, 0.5, 0.0, 0.0]).unwrap();
    let opts = MotionOptions {
        timeout: Duration::from_millis(600),
        ..MotionOptions::full_speed()
    };
    let err = arm.move_joints(&t, &opts).await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
    assert!(
        err.to_string().contains("elbow_flex") && !err.to_string().contains("shoulder_pan"),
        "{err}"
    );
    // Held where it stopped (a sync write has no reply: wait for the bytes).
    assert!(wait_until(|| {
        let s = emu.servo(3).unwrap();
        s.goal == s.ticks && s.ticks == 2300
    }));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn disconnect_can_leave_torque_on_and_the_arm_reconnects() {
    let dir = temp_dir("torque-kept");
    let arm = omx(&dir, "torque_off_on_disconnect = false");
    arm.connect().await.unwrap();
    let t = JointPositions::new(vec![0.3, 0.0, 0.0, 0.0]).unwrap();
    assert!(arm.move_joints(&t, &fast()).await.unwrap().reached);
    arm.disconnect().await.unwrap();
    let emu = arm.emulator().unwrap();
    assert!(emu.servos().iter().all(|s| s.torque), "torque kept");
    assert_eq!(
        arm.get_joint_state().await.unwrap_err().kind(),
        ErrorKind::NotConnected
    );
    arm.connect().await.unwrap();
    let q = arm.get_joint_positions().await.unwrap();
    assert!((q[0] - 0.3).abs() < 1e-3, "{q:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_safety_stack_wraps_the_arm_and_its_watchdog_stops_a_silent_stream() {
    use robot_interface::safety::SafetyBuilder;
    let dir = temp_dir("watchdog");
    let arm = SafetyBuilder::new(so101(&dir, ""))
        .watchdog_period(Duration::from_millis(50))
        .build();
    arm.connect().await.unwrap();
    let mut q = vec![0.0; 5];
    for k in 0..5 {
        q[0] = 0.002 * f64::from(k);
        arm.servo_joints(&JointPositions::new(q.clone()).unwrap())
            .await
            .unwrap();
    }
    let mut tripped = false;
    for _ in 0..200 {
        tokio::time::sleep(Duration::from_millis(5)).await;
        let st = arm.status().await.unwrap();
        if st.faults.iter().any(|f| f.source == "watchdog") {
            tripped = true;
            break;
        }
    }
    assert!(tripped, "the watchdog tripped within a bounded wait");
    // Out of limits through the stack: refused before the backend.
    let bad = JointPositions::new(vec![0.0, 0.0, 9.0, 0.0, 0.0]).unwrap();
    let e = arm.move_joints(&bad, &fast()).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::LimitViolation);
}

#[tokio::test(start_paused = true)]
async fn the_arm_works_under_tokios_paused_test_clock() {
    // Bus waits use no tokio timer, so auto-advance cannot time them out.
    let dir = temp_dir("paused");
    let arm = so101(&dir, "");
    arm.connect().await.unwrap();
    let t = JointPositions::new(vec![0.2, 0.1, 0.0, 0.0, 0.0]).unwrap();
    assert!(arm.move_joints(&t, &fast()).await.unwrap().reached);
    arm.servo_joints(&t).await.unwrap();
    arm.disconnect().await.unwrap();
}
