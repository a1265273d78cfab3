//! Joint calibration: how a servo's ticks map to joint radians (and the
//! gripper's ticks to jaw width), saved to and loaded from a TOML file.
//!
//! Each joint has a **homing offset** (the joint's zero is at tick
//! `2048 + homing_offset`), a **direction** (`1`, or `-1` for a servo
//! mounted mirrored, so that positive radians turn the joint the way the
//! arm model says), and the **tick range** it may move in, recorded with the
//! arm's real end stops. The mapping is done on the host; nothing is written
//! to the servos' EEPROM, so one file describes one physical arm and can be
//! swapped without re-flashing servos.
//!
//! ```toml
//! arm = "so101"
//!
//! [[joints]]
//! name = "shoulder_pan"
//! id = 1
//! homing_offset = 0      # ticks: zero is at tick 2048 + homing_offset
//! direction = 1          # -1 for a mirrored servo
//! range_min = 1024       # ticks
//! range_max = 3072
//!
//! [gripper]
//! id = 6
//! closed = 2048          # tick at zero width
//! open = 3400            # tick at the full width
//! ```
//!
//! [`Recorder`] is the pure half of the LeRobot-style calibration routine
//! ([`ServoArm::calibrate`](crate::ServoArm::calibrate)): it takes a middle
//! pose and then position samples while a person moves each joint through
//! its range with torque off, and builds a [`Calibration`].

use std::path::Path;

use robot_interface::{ArmModel, Result, RobotError};
use serde::{Deserialize, Serialize};

/// Ticks per revolution of every supported servo.
pub const TICKS_PER_REV: i32 = 4096;
/// The centre tick.
pub const CENTER_TICK: i32 = 2048;
/// Radians per tick.
pub const RAD_PER_TICK: f64 = std::f64::consts::TAU / TICKS_PER_REV as f64;
/// The smallest range, in ticks, a sweep must cover for a joint to count
/// as calibrated.
pub const MIN_SWEEP_TICKS: i32 = 40;

/// One joint's calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointCalibration {
    /// The joint's name in the arm model.
    pub name: String,
    /// The servo id.
    pub id: u8,
    /// Ticks from the centre (2048) to the joint's zero.
    pub homing_offset: i32,
    /// `1`, or `-1` for a mirrored servo.
    pub direction: i32,
    /// The lowest tick the joint may be commanded to.
    pub range_min: i32,
    /// The highest tick the joint may be commanded to.
    pub range_max: i32,
}

impl JointCalibration {
    /// The tick at the joint's zero.
    pub fn zero_tick(&self) -> i32 {
        CENTER_TICK + self.homing_offset
    }

    /// The joint angle at `tick`, rad.
    pub fn to_radians(&self, tick: i32) -> f64 {
        f64::from(self.direction) * f64::from(tick - self.zero_tick()) * RAD_PER_TICK
    }

    /// The tick nearest to joint angle `rad`.
    pub fn to_ticks(&self, rad: f64) -> i32 {
        self.zero_tick() + (f64::from(self.direction) * rad / RAD_PER_TICK).round() as i32
    }

    /// A velocity in ticks/s as rad/s.
    pub fn velocity_to_radians(&self, ticks_per_s: f64) -> f64 {
        f64::from(self.direction) * ticks_per_s * RAD_PER_TICK
    }

    /// The calibrated range in radians, low to high.
    pub fn range_radians(&self) -> (f64, f64) {
        let a = self.to_radians(self.range_min);
        let b = self.to_radians(self.range_max);
        (a.min(b), a.max(b))
    }
}

/// The gripper servo's calibration: its ticks at zero and full width.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperCalibration {
    /// The servo id.
    pub id: u8,
    /// The tick with the jaws closed (zero width).
    pub closed: i32,
    /// The tick with the jaws fully open.
    pub open: i32,
}

impl GripperCalibration {
    /// The jaw width at `tick`, m, for a gripper opening to `max_width`.
    pub fn width(&self, tick: i32, max_width: f64) -> f64 {
        let span = f64::from(self.open - self.closed);
        if span == 0.0 {
            return 0.0;
        }
        (f64::from(tick - self.closed) / span * max_width).clamp(0.0, max_width)
    }

    /// The tick for a jaw width of `width` m.
    pub fn tick(&self, width: f64, max_width: f64) -> i32 {
        let f = if max_width > 0.0 {
            (width / max_width).clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.closed + (f * f64::from(self.open - self.closed)).round() as i32
    }
}

/// An arm's calibration: see the [module docs](self).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// The arm it was made for (the config's `arm`).
    pub arm: String,
    /// One entry per arm joint, base to tip.
    pub joints: Vec<JointCalibration>,
    /// The gripper, where the arm has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper: Option<GripperCalibration>,
}

impl Calibration {
    /// The mapping of a never-calibrated arm: zero at the centre tick,
    /// direction 1, the whole turn allowed; the gripper closed at the
    /// centre and open a quarter turn further.
    pub fn nominal(arm: &str, model: &ArmModel, ids: &[u8], gripper: Option<u8>) -> Self {
        Self {
            arm: arm.to_owned(),
            joints: model
                .joints
                .iter()
                .zip(ids)
                .map(|(j, &id)| JointCalibration {
                    name: j.name.clone(),
                    id,
                    homing_offset: 0,
                    direction: 1,
                    range_min: 0,
                    range_max: TICKS_PER_REV - 1,
                })
                .collect(),
            gripper: gripper.map(|id| GripperCalibration {
                id,
                closed: CENTER_TICK,
                open: CENTER_TICK + TICKS_PER_REV / 4,
            }),
        }
    }

    /// Loads a calibration file.
    ///
    /// # Errors
    /// [`RobotError::Configuration`] naming the file if it cannot be read or
    /// is malformed.
    pub fn load(path: &Path) -> Result<Self> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| {
            RobotError::config(shown.clone(), format!("cannot read calibration: {e}"))
        })?;
        toml::from_str(&text)
            .map_err(|e| RobotError::config(shown, format!("malformed calibration file: {e}")))
    }

    /// Saves to `path` (creating its folder), as TOML with a header comment.
    ///
    /// # Errors
    /// [`RobotError::Configuration`] naming the file if it cannot be written.
    pub fn save(&self, path: &Path) -> Result<()> {
        let shown = path.display().to_string();
        let body = toml::to_string(self).map_err(|e| {
            RobotError::config(shown.clone(), format!("cannot encode calibration: {e}"))
        })?;
        if let Some(dir) = path.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir).map_err(|e| {
                RobotError::config(shown.clone(), format!("cannot create its folder: {e}"))
            })?;
        }
        let text = format!(
            "# armkit servo calibration for arm `{}`.\n\
             # Joint zero is at tick 2048 + homing_offset; direction -1 marks a mirrored servo;\n\
             # range_min..range_max are the ticks the joint may be commanded to.\n\n{body}",
            self.arm
        );
        std::fs::write(path, text)
            .map_err(|e| RobotError::config(shown, format!("cannot write calibration: {e}")))
    }

    /// Checks that this calibration fits the arm: one entry per joint in
    /// model order with the configured ids, directions of ±1, non-empty
    /// ranges, and a gripper entry exactly when the arm has a gripper servo.
    ///
    /// # Errors
    /// [`RobotError::Configuration`] naming `source` and the first mismatch.
    pub fn check(
        &self,
        source: &str,
        model: &ArmModel,
        ids: &[u8],
        gripper: Option<u8>,
    ) -> Result<()> {
        let bad = |d: String| Err(RobotError::config(source.to_owned(), d));
        if self.joints.len() != model.dof() {
            return bad(format!(
                "{} joints calibrated; arm `{}` has {} ({})",
                self.joints.len(),
                model.name,
                model.dof(),
                model.joint_names().join(", ")
            ));
        }
        for ((c, j), &id) in self.joints.iter().zip(&model.joints).zip(ids) {
            if c.name != j.name {
                return bad(format!(
                    "entry `{}` is where joint `{}` belongs",
                    c.name, j.name
                ));
            }
            if c.id != id {
                return bad(format!(
                    "joint `{}` is calibrated for servo {}, but the config gives servo {id}",
                    c.name, c.id
                ));
            }
            if c.direction != 1 && c.direction != -1 {
                return bad(format!(
                    "joint `{}` has direction {}; expected 1 or -1",
                    c.name, c.direction
                ));
            }
            if c.range_min >= c.range_max {
                return bad(format!(
                    "joint `{}` has an empty tick range {}..{}",
                    c.name, c.range_min, c.range_max
                ));
            }
        }
        match (&self.gripper, gripper) {
            (None, None) => Ok(()),
            (Some(g), Some(id)) if g.id == id && g.open != g.closed => Ok(()),
            (Some(g), Some(id)) if g.id != id => bad(format!(
                "the gripper is calibrated for servo {}, but the config gives servo {id}",
                g.id
            )),
            (Some(_), Some(_)) => bad("the gripper's open and closed ticks are equal".into()),
            (None, Some(_)) => bad("the arm has a gripper servo but no [gripper] entry".into()),
            (Some(_), None) => {
                bad("a [gripper] entry, but the config names no gripper servo".into())
            }
        }
    }
}

/// Records a calibration sweep: a middle pose, then position samples.
#[derive(Debug, Clone)]
pub struct Recorder {
    previous: Calibration,
    middle: Vec<i32>,
    min: Vec<i32>,
    max: Vec<i32>,
}

impl Recorder {
    /// Starts from `previous` (which gives the directions, and which end of
    /// the gripper's range is closed) and the middle pose, one tick per
    /// joint plus the gripper's last.
    pub fn new(previous: Calibration, middle: Vec<i32>) -> Self {
        Self {
            min: middle.clone(),
            max: middle.clone(),
            previous,
            middle,
        }
    }

    /// Adds one sample of every servo (same order as the middle pose).
    pub fn sample(&mut self, ticks: &[i32]) {
        for (i, &t) in ticks.iter().enumerate() {
            if let (Some(lo), Some(hi)) = (self.min.get_mut(i), self.max.get_mut(i)) {
                *lo = (*lo).min(t);
                *hi = (*hi).max(t);
            }
        }
    }

    /// The ranges recorded so far, `(min, max)` ticks per servo.
    pub fn ranges(&self) -> Vec<(i32, i32)> {
        self.min
            .iter()
            .copied()
            .zip(self.max.iter().copied())
            .collect()
    }

    /// The calibration: homing offsets from the middle pose, ranges from the
    /// samples, directions from the previous calibration.
    ///
    /// # Errors
    /// [`RobotError::Configuration`] naming every joint that moved less than
    /// [`MIN_SWEEP_TICKS`].
    pub fn finish(&self) -> Result<Calibration> {
        let mut out = self.previous.clone();
        let mut unswept = Vec::new();
        for (i, j) in out.joints.iter_mut().enumerate() {
            let (lo, hi) = (self.min[i], self.max[i]);
            if hi - lo < MIN_SWEEP_TICKS {
                unswept.push(j.name.clone());
                continue;
            }
            j.homing_offset = self.middle[i] - CENTER_TICK;
            j.range_min = lo;
            j.range_max = hi;
        }
        if let Some(g) = out.gripper.as_mut() {
            let i = self.previous.joints.len();
            if let (Some(&lo), Some(&hi)) = (self.min.get(i), self.max.get(i)) {
                if hi - lo < MIN_SWEEP_TICKS {
                    unswept.push("gripper".into());
                } else if g.closed <= g.open {
                    (g.closed, g.open) = (lo, hi);
                } else {
                    (g.closed, g.open) = (hi, lo);
                }
            }
        }
        if !unswept.is_empty() {
            return Err(RobotError::config(
                "calibration",
                format!(
                    "these joints moved less than {MIN_SWEEP_TICKS} ticks during the sweep: {}; \
                     move each joint from end to end and try again",
                    unswept.join(", ")
                ),
            ));
        }
        Ok(out)
    }
}

/// A step of the calibration routine, shown to the person doing it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum CalibrationStep {
    /// Torque is off: move every joint to the middle of its range (the pose
    /// that becomes zero), then confirm.
    MoveToMiddle,
    /// Move every joint, one by one, from end stop to end stop; confirm when
    /// done.
    SweepRanges,
}

impl std::fmt::Display for CalibrationStep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            CalibrationStep::MoveToMiddle => {
                "torque is off: move every joint to the middle of its range, then confirm"
            }
            CalibrationStep::SweepRanges => {
                "move each joint slowly from one end stop to the other, then confirm"
            }
        })
    }
}

/// The person (or script) doing a calibration.
#[async_trait::async_trait]
pub trait CalibrationOperator: Send {
    /// Shows `step` and returns once it is done (for a person: once they
    /// confirm).
    async fn instruct(&mut self, step: CalibrationStep);

    /// Called after each sample of the sweep with the `(min, max)` ticks so
    /// far (arm joints, then the gripper); returns `true` once the sweep is
    /// finished.
    async fn sweep_done(&mut self, ranges: &[(i32, i32)]) -> bool;
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_interface::JointSpec;

    fn model() -> ArmModel {
        ArmModel::new(
            "two",
            vec![
                JointSpec::revolute("a", -1.0, 1.0, 1.0, 1.0, 1.0),
                JointSpec::revolute("b", -1.0, 1.0, 1.0, 1.0, 1.0),
            ],
        )
        .expect("valid")
    }

    #[test]
    fn a_mirrored_joint_turns_the_other_way() {
        let mut j = Calibration::nominal("two", &model(), &[1, 2], None).joints[0].clone();
        j.homing_offset = 100;
        assert_eq!(j.to_ticks(0.0), 2148);
        let up = j.to_ticks(0.5);
        j.direction = -1;
        let mirrored = j.to_ticks(0.5);
        assert_eq!(up - 2148, 2148 - mirrored);
        assert!((j.to_radians(mirrored) - 0.5).abs() < RAD_PER_TICK);
    }

    #[test]
    fn save_and_load_round_trip() {
        let mut c = Calibration::nominal("two", &model(), &[1, 2], Some(3));
        c.joints[1].direction = -1;
        c.joints[1].homing_offset = -37;
        let dir = std::env::temp_dir().join(format!("armkit-cal-{}", std::process::id()));
        let path = dir.join("two.calibration.toml");
        c.save(&path).expect("save");
        let back = Calibration::load(&path).expect("load");
        assert_eq!(back, c);
        back.check("test", &model(), &[1, 2], Some(3))
            .expect("fits");
        assert!(back.check("test", &model(), &[1, 5], Some(3)).is_err());
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn the_recorder_takes_offsets_from_the_middle_and_ranges_from_the_sweep() {
        let prev = Calibration::nominal("two", &model(), &[1, 2], Some(3));
        let mut r = Recorder::new(prev, vec![2100, 1900, 2048]);
        r.sample(&[1500, 1800, 2048]);
        r.sample(&[2600, 2500, 2900]);
        let c = r.finish().expect("swept");
        assert_eq!(c.joints[0].homing_offset, 52);
        assert_eq!((c.joints[0].range_min, c.joints[0].range_max), (1500, 2600));
        assert_eq!((c.joints[1].range_min, c.joints[1].range_max), (1800, 2500));
        let g = c.gripper.expect("gripper");
        assert_eq!((g.closed, g.open), (2048, 2900));
    }

    #[test]
    fn a_joint_left_out_of_the_sweep_is_named() {
        let prev = Calibration::nominal("two", &model(), &[1, 2], None);
        let mut r = Recorder::new(prev, vec![2048, 2048]);
        r.sample(&[1000, 2050]);
        let err = r.finish().unwrap_err();
        assert!(
            err.to_string().contains('b') && !err.to_string().contains(" a,"),
            "{err}"
        );
    }

    #[test]
    fn gripper_ticks_map_to_width_either_way_round() {
        let g = GripperCalibration {
            id: 6,
            closed: 3000,
            open: 2000,
        };
        assert_eq!(g.tick(0.0, 0.08), 3000);
        assert_eq!(g.tick(0.08, 0.08), 2000);
        assert!((g.width(2500, 0.08) - 0.04).abs() < 1e-12);
    }
}
