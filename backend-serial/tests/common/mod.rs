//! Shared helpers: emulated arms built from TOML, calibration files in
//! per-test folders, bounded waits on the emulator.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use backend_serial::ServoArm;
use backend_serial::calibration::{Calibration, GripperCalibration, JointCalibration};

/// A fresh folder for one test's files.
pub fn temp_dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("armkit-serial-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// An SO-101 calibration: wide ranges, `wrist_flex` mirrored, an offset on
/// `elbow_flex`.
pub fn so101_calibration() -> Calibration {
    let names = [
        "shoulder_pan",
        "shoulder_lift",
        "elbow_flex",
        "wrist_flex",
        "wrist_roll",
    ];
    Calibration {
        arm: "so101".into(),
        joints: names
            .iter()
            .enumerate()
            .map(|(i, n)| JointCalibration {
                name: (*n).into(),
                id: i as u8 + 1,
                homing_offset: if *n == "elbow_flex" { 100 } else { 0 },
                direction: if *n == "wrist_flex" { -1 } else { 1 },
                range_min: 300,
                range_max: 3800,
            })
            .collect(),
        gripper: Some(GripperCalibration {
            id: 6,
            closed: 2000,
            open: 3000,
        }),
    }
}

/// An OMX calibration: ids 11..14, gripper 15 closing toward higher ticks.
pub fn omx_calibration() -> Calibration {
    Calibration {
        arm: "omx".into(),
        joints: (1..=4)
            .map(|i| JointCalibration {
                name: format!("joint{i}"),
                id: 10 + i as u8,
                homing_offset: 0,
                direction: 1,
                range_min: 200,
                range_max: 3900,
            })
            .collect(),
        gripper: Some(GripperCalibration {
            id: 15,
            closed: 2900,
            open: 1900,
        }),
    }
}

/// Settings for an emulated SO-101; `extra` is appended to the `[serial]`
/// table. The bus timeouts are roomy (5 attempts of 200 ms) because a
/// loaded 2-core machine can stall a thread for hundreds of milliseconds;
/// they only cost time where a test makes a servo stay silent.
pub fn so101_toml(calibration: Option<&Path>, extra: &str) -> String {
    let cal = calibration.map_or(String::new(), |p| {
        format!("calibration = {:?}\n", p.display().to_string())
    });
    format!(
        "arm = \"so101\"\nport = \"emulated\"\nprotocol = \"feetech-sts\"\nmodel = \"sts3215\"\n\
         ids = [1, 2, 3, 4, 5]\ngripper_id = 6\ntimeout_ms = 200\nretries = 4\npoll_ms = 2\n{cal}{extra}\n"
    )
}

/// Settings for an emulated OMX-style arm.
pub fn omx_toml(calibration: Option<&Path>, extra: &str) -> String {
    let cal = calibration.map_or(String::new(), |p| {
        format!("calibration = {:?}\n", p.display().to_string())
    });
    format!(
        "arm = \"omx\"\nport = \"emulated\"\nprotocol = \"dynamixel\"\nmodel = \"xm430-w350\"\n\
         ids = [11, 12, 13, 14]\ngripper_id = 15\ntimeout_ms = 200\nretries = 4\npoll_ms = 2\n{cal}{extra}\n"
    )
}

/// Builds an arm from settings text.
pub fn arm(settings: &str) -> ServoArm {
    let t: toml::Table = toml::from_str(settings).unwrap();
    ServoArm::from_config(&t, Path::new(".")).unwrap()
}

/// A calibrated emulated SO-101 (calibration saved under `dir`).
pub fn so101(dir: &Path, extra: &str) -> ServoArm {
    let path = dir.join("so101.calibration.toml");
    so101_calibration().save(&path).unwrap();
    arm(&so101_toml(Some(&path), extra))
}

/// A calibrated emulated OMX-style arm.
pub fn omx(dir: &Path, extra: &str) -> ServoArm {
    let path = dir.join("omx.calibration.toml");
    omx_calibration().save(&path).unwrap();
    arm(&omx_toml(Some(&path), extra))
}

/// Polls `cond` until it holds, for at most 5 s (a bound, not a timing).
pub fn wait_until(mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    cond()
}
