//! The configs shipped in `configs/`: the emulated ones connect and move
//! with their shipped calibration; the real ones name their port when it is
//! missing.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use backend_serial::ServoArm;
use robot_interface::{ErrorKind, GripperCommand, MotionOptions, RobotInterface};

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}

fn serial_table(file: &str) -> toml::Table {
    let text = std::fs::read_to_string(configs().join(file)).unwrap();
    let mut t: toml::Table = toml::from_str(&text).unwrap();
    assert_eq!(t["backend"].as_str(), Some("serial"), "{file}");
    t.remove("serial").unwrap().as_table().unwrap().clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_emulated_configs_connect_and_move_like_hello_arm() {
    for file in ["so101-emulated.toml", "omx-emulated.toml"] {
        let arm = ServoArm::from_config(&serial_table(file), &configs()).unwrap();
        assert!(arm.is_calibrated(), "{file} ships a calibration");
        arm.connect().await.unwrap();
        let q0 = arm.get_joint_positions().await.unwrap();
        let target: Vec<f64> = arm
            .model()
            .joints
            .iter()
            .zip(q0.as_slice())
            .map(|(j, q)| j.clamp(q + 0.2))
            .collect();
        let target = arm.model().positions(target).unwrap();
        let opts = MotionOptions {
            timeout: Duration::from_secs(10),
            ..MotionOptions::default()
        };
        let out = arm.move_joints(&target, &opts).await.unwrap();
        assert!(out.reached, "{file}: {out:?}");
        let open = arm.control_gripper(GripperCommand::Open).await.unwrap();
        let closed = arm
            .control_gripper(GripperCommand::Close { force: 10.0 })
            .await
            .unwrap();
        assert!(open.width > closed.width && !closed.holding, "{file}");
        arm.disconnect().await.unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_real_configs_parse_and_name_a_missing_port() {
    for (file, port) in [("so101.toml", "/dev/ttyACM0"), ("omx.toml", "/dev/ttyUSB0")] {
        let arm = ServoArm::from_config(&serial_table(file), &configs()).unwrap();
        if Path::new(port).exists() {
            continue; // a real adapter is plugged in here
        }
        let err = arm.connect().await.unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Configuration, "{file}: {err}");
        assert!(err.to_string().contains(port), "{file}: {err}");
    }
}

#[test]
fn the_example_calibrations_parse_and_fit_their_arms() {
    for (file, arm) in [("so101.example.toml", "so101"), ("omx.example.toml", "omx")] {
        let c =
            backend_serial::Calibration::load(&configs().join("calibration").join(file)).unwrap();
        let model = backend_serial::arms::arm_model(arm).unwrap();
        let ids: Vec<u8> = c.joints.iter().map(|j| j.id).collect();
        c.check(file, &model, &ids, c.gripper.as_ref().map(|g| g.id))
            .unwrap();
    }
}
