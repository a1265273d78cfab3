//! The shipped CAN config files: they parse, the emulated ones run the
//! hello_arm flow through the default safety stack, the real ones name
//! their missing interface.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use robot_interface::safety::SafetyBuilder;
use robot_interface::{ErrorKind, GripperCommand, MotionOptions, RobotInterface};

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}

fn load(name: &str) -> robot_interface::Result<Box<dyn RobotInterface>> {
    let text = std::fs::read_to_string(configs().join(name)).unwrap();
    let file: toml::Table = toml::from_str(&text).unwrap();
    assert_eq!(file["backend"].as_str(), Some("can"), "{name}");
    backend_can::robot_from_config(file["can"].as_table().unwrap(), &configs())
}

async fn hello_arm(name: &str) {
    let robot = SafetyBuilder::new(load(name).unwrap()).build();
    robot.connect().await.unwrap();
    let q = robot.get_joint_positions().await.unwrap();
    let target: Vec<f64> = robot
        .model()
        .joints
        .iter()
        .zip(q.as_slice())
        .map(|(j, q)| j.clamp(q + 0.2))
        .collect();
    let target = robot.model().positions(target).unwrap();
    let out = robot
        .move_joints(&target, &MotionOptions::default())
        .await
        .unwrap();
    assert!(out.reached, "{name}: {out:?}");
    match robot
        .control_gripper(GripperCommand::Close { force: 20.0 })
        .await
    {
        Ok(g) => assert!(g.width.abs() < 1e-3, "{name}: {g:?}"),
        Err(e) => assert_eq!(e.kind(), ErrorKind::Unsupported, "{name}: {e}"),
    }
    let st = robot.status().await.unwrap();
    assert!(st.connected && st.faults.is_empty(), "{name}: {st:?}");
    robot.disconnect().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn the_emulated_ur5e_config_runs_hello_arm() {
    hello_arm("can-ur5e-emulated.toml").await;
}

#[tokio::test(start_paused = true)]
async fn the_emulated_mit_config_runs_hello_arm() {
    hello_arm("can-mit6-emulated.toml").await;
}

#[tokio::test]
async fn the_real_configs_use_the_ur5e_urdf_and_name_a_missing_interface() {
    for name in ["can-ur5e.toml", "can-mit6.toml"] {
        let robot = load(name).unwrap();
        if name == "can-ur5e.toml" {
            let m = robot.model();
            assert_eq!(m.name, "ur5e");
            assert_eq!(m.joints[2].name, "elbow_joint");
            assert!((m.joints[2].upper - std::f64::consts::PI).abs() < 1e-9);
            assert!(m.gripper.is_some());
        }
        // No can0 on a test machine: a Configuration error that names it.
        if std::path::Path::new("/sys/class/net/can0").exists() {
            continue;
        }
        let e = robot.connect().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Configuration, "{name}: {e}");
        assert!(e.to_string().contains("can0"), "{name}: {e}");
    }
}
