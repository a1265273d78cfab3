//! Calibrates a servo arm the LeRobot way and saves the file its config
//! names.
//!
//! ```sh
//! cargo run -p backend-serial --example calibrate -- configs/so101.toml
//! ```
//!
//! With torque off, you put every joint in the middle of its range and press
//! Enter, then move each joint from end stop to end stop and press Enter
//! again. The middle pose becomes zero; the ranges become the limits the arm
//! may be commanded to. Directions (mirrored servos) are kept from the
//! existing calibration file, or are 1 for a first calibration: edit the file
//! if a joint turns the wrong way.

use std::io::BufRead;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use backend_serial::ServoArm;
use backend_serial::calibration::{CalibrationOperator, CalibrationStep};
use robot_interface::{RobotError, RobotInterface};

/// Prompts on stdout and waits for Enter on stdin.
struct Console {
    enter: Arc<AtomicBool>,
    shown: usize,
}

impl Console {
    fn new() -> Self {
        let enter = Arc::new(AtomicBool::new(false));
        let e = Arc::clone(&enter);
        std::thread::spawn(move || {
            for _ in std::io::stdin().lock().lines() {
                e.store(true, Ordering::SeqCst);
            }
        });
        Self { enter, shown: 0 }
    }
}

#[async_trait::async_trait]
impl CalibrationOperator for Console {
    async fn instruct(&mut self, step: CalibrationStep) {
        println!("\n{step}; press Enter.");
        self.enter.store(false, Ordering::SeqCst);
        if step == CalibrationStep::MoveToMiddle {
            while !self.enter.swap(false, Ordering::SeqCst) {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    }

    async fn sweep_done(&mut self, ranges: &[(i32, i32)]) -> bool {
        self.shown += 1;
        if self.shown.is_multiple_of(10) {
            let line: Vec<String> = ranges
                .iter()
                .map(|(a, b)| format!("{a:>4}..{b:<4}"))
                .collect();
            print!("\r{}", line.join("  "));
            use std::io::Write;
            let _ = std::io::stdout().flush();
        }
        self.enter.swap(false, Ordering::SeqCst)
    }
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "configs/so101.toml".to_owned());
    if let Err(e) = run(Path::new(&path)).await {
        eprintln!("calibrate: {e}");
        std::process::exit(1);
    }
}

async fn run(config: &Path) -> Result<(), RobotError> {
    let text = std::fs::read_to_string(config)
        .map_err(|e| RobotError::config(config.display().to_string(), e.to_string()))?;
    let file: toml::Table = toml::from_str(&text)
        .map_err(|e| RobotError::config(config.display().to_string(), e.to_string()))?;
    let Some(serial) = file.get("serial").and_then(|s| s.as_table()) else {
        return Err(RobotError::config(
            config.display().to_string(),
            "no [serial] section",
        ));
    };
    let arm = ServoArm::from_config(serial, config.parent().unwrap_or(Path::new(".")))?;
    arm.connect().await?;
    let cal = arm
        .calibrate(&mut Console::new(), Duration::from_secs(600))
        .await?;
    println!();
    for j in &cal.joints {
        println!(
            "  {:<14} offset {:>5}  direction {:>2}  range {}..{}",
            j.name, j.homing_offset, j.direction, j.range_min, j.range_max
        );
    }
    match &arm.config().calibration {
        Some(p) => println!("saved to {}", p.display()),
        None => println!("the config names no calibration file: nothing saved"),
    }
    arm.disconnect().await
}
