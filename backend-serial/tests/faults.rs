//! The fault table of issue 7, row by row, on both protocols: what the arm
//! does when the bus drops, corrupts or flags replies.

#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use backend_serial::emulator::{FaultRule, InjectedFault};
use backend_serial::{ServoArm, dynamixel, feetech};
use robot_interface::{
    ErrorKind, GripperCommand, JointPositions, Mode, MotionOptions, RobotInterface,
};

use common::*;

fn opts() -> MotionOptions {
    MotionOptions {
        timeout: Duration::from_secs(10),
        ..MotionOptions::full_speed()
    }
}

async fn both(test: &str) -> Vec<(&'static str, ServoArm)> {
    let dir = temp_dir(test);
    let arms = vec![("so101", so101(&dir, "")), ("omx", omx(&dir, ""))];
    for (_, a) in &arms {
        a.connect().await.unwrap();
    }
    arms
}

/// The second arm joint's servo id and label.
fn second(name: &str) -> (u8, &'static str) {
    if name == "so101" {
        (2, "servo 2 (joint shoulder_lift)")
    } else {
        (12, "servo 12 (joint joint2)")
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_reply_is_retried_a_bounded_number_of_times_then_times_out_naming_servo_and_instruction()
 {
    for (name, arm) in both("drop").await {
        let emu = arm.emulator().unwrap();
        let (id, label) = second(name);
        // Transient: one reply lost, the retry gets it.
        emu.inject(FaultRule::times(InjectedFault::DropReply, id, 1));
        arm.get_joint_state().await.unwrap();
        assert!(arm.bus_stats().await.unwrap().retries >= 1, "{name}");
        // Persistent: 1 + 4 retries (the test config), then a Timeout.
        let dropped = emu.stats().dropped;
        emu.inject(FaultRule::always(InjectedFault::DropReply, id));
        let err = arm.get_joint_state().await.unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Timeout, "{name}: {err}");
        let msg = err.to_string();
        assert!(
            msg.contains(label) && msg.contains("sync read present"),
            "{name}: {msg}"
        );
        assert!(msg.contains("5 attempts"), "{name}: {msg}");
        assert_eq!(
            emu.stats().dropped - dropped,
            5,
            "{name}: exactly five attempts"
        );
        if let robot_interface::RobotError::Timeout { pending, .. } = &err {
            assert_eq!(pending, &vec![label.to_owned()]);
        }
        emu.clear_faults();
        arm.get_joint_state().await.unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_before_a_reply_is_skipped_by_resynchronising() {
    for (name, arm) in both("garbage").await {
        let emu = arm.emulator().unwrap();
        let (id, _) = second(name);
        let junk = vec![0xFF, 0xFF, 0xFD, 0x00, 0x07, 0xFF, 0x13, 0xFF, 0xFF];
        emu.inject(FaultRule::always(InjectedFault::GarbageBefore(junk), id));
        let before = arm.bus_stats().await.unwrap();
        let target = arm
            .model()
            .positions(
                vec![0.1, 0.2, 0.0, 0.0]
                    .into_iter()
                    .chain(std::iter::repeat_n(0.0, arm.model().dof() - 4))
                    .collect::<Vec<_>>(),
            )
            .unwrap();
        assert!(
            arm.move_joints(&target, &opts()).await.unwrap().reached,
            "{name}"
        );
        let after = arm.bus_stats().await.unwrap();
        assert!(
            after.garbage_bytes > before.garbage_bytes,
            "{name}: {after:?}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_corrupted_reply_is_dropped_and_retried() {
    for (name, arm) in both("corrupt").await {
        let emu = arm.emulator().unwrap();
        let (id, label) = second(name);
        emu.inject(FaultRule::times(InjectedFault::CorruptReply, id, 2));
        let before = arm.bus_stats().await.unwrap();
        arm.get_joint_state().await.unwrap();
        let after = arm.bus_stats().await.unwrap();
        assert_eq!(after.corrupt_replies - before.corrupt_replies, 2, "{name}");
        assert!(after.retries - before.retries >= 2, "{name}");
        // Corrupt every time: a communication error naming the servo.
        emu.inject(FaultRule::always(InjectedFault::CorruptReply, id));
        let err = arm.get_joint_state().await.unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Communication, "{name}: {err}");
        let msg = err.to_string();
        assert!(
            msg.contains(label) && msg.contains("corrupt"),
            "{name}: {msg}"
        );
        assert!(
            msg.contains(if name == "omx" { "CRC" } else { "checksum" }),
            "{msg}"
        );
        emu.clear_faults();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_error_bit_is_a_device_fault_naming_the_servo_and_the_decoded_error() {
    let dir = temp_dir("error-bit");
    // Dynamixel: a data range error on the gripper's writes.
    let arm = omx(&dir, "");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    emu.inject(
        FaultRule::always(InjectedFault::ErrorBits(0x04), 15)
            .on_instruction(dynamixel::instruction::WRITE),
    );
    let err = arm
        .control_gripper(GripperCommand::Close { force: 5.0 })
        .await
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::DeviceFault, "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("servo 15 (gripper)") && msg.contains("data range error"),
        "{msg}"
    );
    assert!(msg.contains("write goal current"), "{msg}");
    emu.clear_faults();
    // Feetech: the angle-limit bit on a read.
    let arm = so101(&dir, "");
    arm.connect().await.unwrap();
    let emu = arm.emulator().unwrap();
    emu.inject(
        FaultRule::always(InjectedFault::ErrorBits(feetech::StatusError::ANGLE), 4)
            .on_instruction(feetech::instruction::SYNC_READ),
    );
    let err = arm.get_joint_state().await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::DeviceFault, "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("servo 4 (joint wrist_flex)") && msg.contains("angle limit error"),
        "{msg}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_overload_shows_in_status_stops_motion_and_clears_with_reset() {
    for (name, arm) in both("overload").await {
        let emu = arm.emulator().unwrap();
        let (id, label) = second(name);
        let mut far = vec![0.0; arm.model().dof()];
        far[0] = 1.5;
        far[1] = -1.2;
        let far = JointPositions::new(far).unwrap();
        let slow = MotionOptions {
            velocity_scale: 0.2,
            ..opts()
        };
        let mover = {
            let far = far.clone();
            let arm = &arm;
            async move { arm.move_joints(&far, &slow).await }
        };
        let trigger = async {
            // Once the motion is under way, overload the second joint.
            while emu.servo(id).unwrap().velocity == 0.0 {
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
            emu.overload(id);
        };
        let (moved, ()) = tokio::join!(mover, trigger);
        let err = moved.unwrap_err();
        assert_eq!(err.kind(), ErrorKind::DeviceFault, "{name}: {err}");
        assert!(
            err.to_string().contains(label) && err.to_string().contains("overload"),
            "{name}: {err}"
        );
        let status = arm.status().await.unwrap();
        assert_eq!(status.mode, Mode::Fault, "{name}");
        assert!(
            status
                .faults
                .iter()
                .any(|f| f.source == label && f.message.contains("overload")),
            "{status:?}"
        );
        // Motion stopped: every servo comes to rest short of the far target.
        assert!(
            wait_until(|| emu
                .servos()
                .iter()
                .all(|s| s.velocity == 0.0 && (!s.torque || s.goal == s.ticks))),
            "{name}"
        );
        let q = arm.get_joint_positions().await.unwrap();
        assert!(
            (q[0] - 1.5).abs() > 0.05,
            "{name}: joint 1 went on to the target"
        );
        let e = arm.move_joints(&far, &opts()).await.unwrap_err();
        assert_eq!(
            e.kind(),
            ErrorKind::DeviceFault,
            "{name}: refused until reset"
        );
        arm.reset().await.unwrap();
        let status = arm.status().await.unwrap();
        assert!(
            status.faults.is_empty() && status.mode == Mode::Idle,
            "{name}: {status:?}"
        );
        assert!(
            arm.move_joints(&far, &opts()).await.unwrap().reached,
            "{name}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_overload_while_idle_appears_in_status() {
    for (name, arm) in both("overload-idle").await {
        let emu = arm.emulator().unwrap();
        let (id, label) = second(name);
        emu.overload(id);
        let status = arm.status().await.unwrap();
        assert_eq!(status.mode, Mode::Fault, "{name}");
        assert_eq!(status.faults.len(), 1, "{status:?}");
        assert_eq!(status.faults[0].source, label);
        assert_eq!(status.faults[0].code, Some(0x20));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_transient_fault_in_a_servo_stream_is_retried_and_a_persistent_one_ends_it() {
    for (name, arm) in both("stream-faults").await {
        let emu = arm.emulator().unwrap();
        let (id, label) = second(name);
        let n = arm.model().dof();
        let mut q = vec![0.0; n];
        for k in 0..30 {
            if k == 10 {
                emu.inject(FaultRule::times(InjectedFault::DropReply, id, 1));
            }
            if k == 15 {
                emu.inject(FaultRule::times(InjectedFault::CorruptReply, id, 1));
            }
            q[0] = 0.003 * f64::from(k);
            arm.servo_joints(&JointPositions::new(q.clone()).unwrap())
                .await
                .unwrap();
        }
        assert_eq!(
            arm.status().await.unwrap().mode,
            Mode::Servoing,
            "{name}: the stream goes on"
        );
        assert!(arm.bus_stats().await.unwrap().retries >= 2, "{name}");
        emu.inject(FaultRule::always(InjectedFault::DropReply, id));
        q[0] += 0.003;
        let err = arm
            .servo_joints(&JointPositions::new(q.clone()).unwrap())
            .await
            .unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Timeout, "{name}: {err}");
        assert!(err.to_string().contains(label), "{name}: {err}");
        emu.clear_faults();
        assert_eq!(
            arm.status().await.unwrap().mode,
            Mode::Stopped,
            "{name}: the stream ended"
        );
        // A new stream may start once the servo answers again.
        arm.servo_joints(&JointPositions::new(q.clone()).unwrap())
            .await
            .unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_replies_within_the_timeout_succeed_and_late_ones_are_retried() {
    for (name, arm) in both("slow").await {
        let emu = arm.emulator().unwrap();
        let (id, _) = second(name);
        emu.inject(FaultRule::times(
            InjectedFault::Slow(Duration::from_millis(5)),
            id,
            1,
        ));
        arm.get_joint_state().await.unwrap();
        let before = arm.bus_stats().await.unwrap();
        // Later than the 200 ms timeout: the late reply is flushed, the retry answers.
        emu.inject(FaultRule::times(
            InjectedFault::Slow(Duration::from_millis(300)),
            id,
            1,
        ));
        let s = arm.get_joint_state().await.unwrap();
        assert_eq!(s.positions.len(), arm.model().dof());
        let after = arm.bus_stats().await.unwrap();
        assert!(after.retries > before.retries, "{name}");
        // And the next exchange is not confused by the stale reply.
        let s2 = arm.get_joint_state().await.unwrap();
        assert!(s2.positions.max_abs_diff(&s.positions) < 1e-9, "{name}");
    }
}
