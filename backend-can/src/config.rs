//! The `[can]` section of an armkit config file, parsed and checked.
//!
//! ```toml
//! backend = "can"
//!
//! [can]
//! protocol = "cia402"        # "cia402" (default) or "mit"
//! interface = "can0"         # a SocketCAN interface, or "virtual" (in-process bus)
//! urdf = "../assets/arms/ur5e/ur5e.urdf"   # limits; relative to the config file
//! cycle_ms = 4.0             # SYNC / control period
//! heartbeat_ms = 100         # CiA 402: producer time written to each drive's 0x1017
//! heartbeat_timeout_ms = 300 # CiA 402: a drive silent this long is lost
//! reply_timeout_ms = 100     # MIT: a motor silent this long is lost
//! sdo_timeout_ms = 100       # CiA 402: per SDO reply
//! transition_timeout_ms = 500  # CiA 402: per state-machine transition
//!
//! [can.emulator]             # present: emulated devices are spawned on the interface
//! tick_ms = 1.0              # their integration / heartbeat clock
//! limit_margin = 1.25        # their own velocity/acceleration limits, × the joint limits
//!
//! [[can.joints]]             # CiA 402: one per arm joint, base to tip
//! name = "shoulder_pan_joint"  # must match the URDF's joint, in order
//! node = 1
//! counts_per_rev = 524288    # encoder counts per motor revolution
//! gear = 101.0               # motor revolutions per joint revolution
//! sign = 1                   # -1 if the drive counts the other way
//! zero_offset = 0            # counts at joint position 0
//! # lower, upper, max_velocity, max_acceleration, max_effort: override the URDF
//!
//! [can.gripper]              # CiA 402 only, optional: a linear axis opening the jaws
//! node = 7
//! counts_per_m = 1000000     # counts per metre of jaw opening
//! # max_width, max_force, max_speed: override the URDF's gripper
//! ```
//!
//! MIT joints instead give `model` (`DM4310`, `DM4340`, `DM8009`, `AK80-9`),
//! `id` (the command id), `reply_id` (Damiao: the master id; CubeMars: the
//! id replies use), `kp`, `kd`, `sign` and `zero_offset` (rad).

use std::path::Path;
use std::time::Duration;

use robot_interface::{ArmModel, GripperSpec, JointKind, JointSpec, Result, RobotError};
use serde::Deserialize;

use crate::cia402::Units;
use crate::mit::{MitLimits, MitModel};

/// Which device protocol the arm's joints speak.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// CANopen CiA 402 servo drives.
    Cia402,
    /// MIT-mode actuators.
    Mit,
}

/// Timing settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// SYNC / control period.
    pub cycle: Duration,
    /// Heartbeat producer time configured on each drive.
    pub heartbeat: Duration,
    /// Heartbeat consumer timeout.
    pub heartbeat_timeout: Duration,
    /// SDO reply timeout.
    pub sdo_timeout: Duration,
    /// Per-transition timeout of the CiA 402 state machine.
    pub transition_timeout: Duration,
    /// MIT: how long a motor may go without replying.
    pub reply_timeout: Duration,
}

impl Default for Timing {
    /// 4 ms cycle, 100 ms heartbeat, 300 ms heartbeat timeout, 100 ms SDO
    /// timeout, 500 ms per transition, 100 ms MIT reply timeout.
    fn default() -> Self {
        Self {
            cycle: Duration::from_millis(4),
            heartbeat: Duration::from_millis(100),
            heartbeat_timeout: Duration::from_millis(300),
            sdo_timeout: Duration::from_millis(100),
            transition_timeout: Duration::from_millis(500),
            reply_timeout: Duration::from_millis(100),
        }
    }
}

/// Settings of the emulated devices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatorSettings {
    /// Their clock tick.
    pub tick: Duration,
    /// Their own velocity and acceleration limits, as a multiple of the
    /// joint limits (> 1 so the drive never limits a legal profile).
    pub limit_margin: f64,
}

impl Default for EmulatorSettings {
    fn default() -> Self {
        Self {
            tick: Duration::from_millis(1),
            limit_margin: 1.25,
        }
    }
}

/// One CiA 402 joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Cia402Joint {
    /// The joint's name (as in the model).
    pub name: String,
    /// Node id.
    pub node: u8,
    /// Position units.
    pub units: Units,
}

/// One MIT-mode joint.
#[derive(Debug, Clone, PartialEq)]
pub struct MitJoint {
    /// The joint's name (as in the model).
    pub name: String,
    /// The motor model.
    pub model: MitModel,
    /// The id commands are sent to.
    pub command_id: u16,
    /// The id replies arrive on.
    pub reply_id: u16,
    /// Position gain, N·m/rad.
    pub kp: f64,
    /// Velocity gain, N·m·s/rad.
    pub kd: f64,
    /// +1 or -1: joint = sign × (motor − zero_offset).
    pub sign: f64,
    /// Motor position at joint position 0, rad.
    pub zero_offset: f64,
}

impl MitJoint {
    /// The motor position for joint position `q`.
    pub fn to_motor(&self, q: f64) -> f64 {
        self.zero_offset + self.sign * q
    }

    /// The joint position for motor position `p`.
    pub fn from_motor(&self, p: f64) -> f64 {
        (p - self.zero_offset) * self.sign
    }

    /// The model's ranges.
    pub fn limits(&self) -> MitLimits {
        self.model.limits()
    }
}

/// The gripper axis (CiA 402).
#[derive(Debug, Clone, PartialEq)]
pub struct GripperAxis {
    /// Node id.
    pub node: u8,
    /// Units: counts per metre of jaw opening.
    pub units: Units,
}

/// A checked `[can]` section.
#[derive(Debug, Clone)]
pub struct CanSettings {
    /// The arm model (joints and limits).
    pub model: ArmModel,
    /// The interface: `virtual` or a SocketCAN name.
    pub interface: String,
    /// The joints' protocol.
    pub protocol: Protocol,
    /// Timing.
    pub timing: Timing,
    /// Emulated devices, if requested.
    pub emulator: Option<EmulatorSettings>,
    /// CiA 402 joints (when `protocol` is CiA 402), in model order.
    pub cia402_joints: Vec<Cia402Joint>,
    /// MIT joints (when `protocol` is MIT), in model order.
    pub mit_joints: Vec<MitJoint>,
    /// The gripper axis.
    pub gripper: Option<GripperAxis>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSettings {
    protocol: Option<String>,
    interface: Option<String>,
    name: Option<String>,
    urdf: Option<String>,
    cycle_ms: Option<f64>,
    heartbeat_ms: Option<u64>,
    heartbeat_timeout_ms: Option<u64>,
    sdo_timeout_ms: Option<u64>,
    transition_timeout_ms: Option<u64>,
    reply_timeout_ms: Option<u64>,
    emulator: Option<RawEmulator>,
    #[serde(default)]
    joints: Vec<toml::Table>,
    gripper: Option<RawGripper>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEmulator {
    tick_ms: Option<f64>,
    limit_margin: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLimits {
    lower: Option<f64>,
    upper: Option<f64>,
    max_velocity: Option<f64>,
    max_acceleration: Option<f64>,
    max_effort: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCia402Joint {
    name: String,
    node: i64,
    counts_per_rev: f64,
    #[serde(default = "one")]
    gear: f64,
    #[serde(default = "one_i")]
    sign: i8,
    #[serde(default)]
    zero_offset: i64,
    lower: Option<f64>,
    upper: Option<f64>,
    max_velocity: Option<f64>,
    max_acceleration: Option<f64>,
    max_effort: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMitJoint {
    name: String,
    model: String,
    id: u16,
    reply_id: Option<u16>,
    kp: f64,
    kd: f64,
    #[serde(default = "one_i")]
    sign: i8,
    #[serde(default)]
    zero_offset: f64,
    lower: Option<f64>,
    upper: Option<f64>,
    max_velocity: Option<f64>,
    max_acceleration: Option<f64>,
    max_effort: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGripper {
    node: i64,
    counts_per_m: f64,
    max_width: Option<f64>,
    max_force: Option<f64>,
    max_speed: Option<f64>,
}

fn one() -> f64 {
    1.0
}
fn one_i() -> i8 {
    1
}

const SRC: &str = "[can]";

fn bad(detail: impl Into<String>) -> RobotError {
    RobotError::config(SRC, detail)
}

fn ms(v: Option<u64>, default: Duration, what: &str) -> Result<Duration> {
    match v {
        None => Ok(default),
        Some(0) => Err(bad(format!(
            "{what} is 0; expected a positive number of milliseconds"
        ))),
        Some(v) => Ok(Duration::from_millis(v)),
    }
}

fn limits_of(name: &str, raw: RawLimits, model: Option<&JointSpec>) -> Result<JointSpec> {
    let pick = |v: Option<f64>, from: Option<f64>, what: &str| {
        v.or(from).ok_or_else(|| {
            bad(format!(
                "joint `{name}` has no {what}: give `{what}` or a `urdf` with the joint"
            ))
        })
    };
    Ok(JointSpec {
        name: name.to_owned(),
        kind: model.map_or(JointKind::Revolute, |m| m.kind),
        lower: pick(raw.lower, model.map(|m| m.lower), "lower")?,
        upper: pick(raw.upper, model.map(|m| m.upper), "upper")?,
        max_velocity: pick(
            raw.max_velocity,
            model.map(|m| m.max_velocity),
            "max_velocity",
        )?,
        max_acceleration: pick(
            raw.max_acceleration,
            model.map(|m| m.max_acceleration),
            "max_acceleration",
        )?,
        max_effort: pick(raw.max_effort, model.map(|m| m.max_effort), "max_effort")?,
    })
}

impl CanSettings {
    /// Parses and checks `settings` (the `[can]` table); relative paths
    /// resolve against `base_dir`.
    ///
    /// # Errors
    /// [`RobotError::Configuration`] naming the setting: unknown keys, a
    /// missing `interface`, bad node ids or duplicates, joints that do not
    /// match the URDF, missing limits, bad units, MIT limits outside the
    /// motor's range.
    pub fn from_toml(settings: &toml::Table, base_dir: &Path) -> Result<Self> {
        let raw: RawSettings = settings
            .clone()
            .try_into()
            .map_err(|e| bad(format!("{e}")))?;
        let protocol = match raw.protocol.as_deref().unwrap_or("cia402") {
            "cia402" => Protocol::Cia402,
            "mit" => Protocol::Mit,
            other => {
                return Err(bad(format!(
                    "protocol `{other}`; expected `cia402` or `mit`"
                )));
            }
        };
        let interface = raw.interface.ok_or_else(|| {
            bad("no `interface`: give a SocketCAN interface such as `can0`, or `virtual`")
        })?;
        let d = Timing::default();
        let cycle = match raw.cycle_ms {
            None => d.cycle,
            Some(c) if c.is_finite() && (0.1..=1000.0).contains(&c) => {
                Duration::from_secs_f64(c / 1000.0)
            }
            Some(c) => return Err(bad(format!("cycle_ms is {c}; expected 0.1 to 1000"))),
        };
        let timing = Timing {
            cycle,
            heartbeat: ms(raw.heartbeat_ms, d.heartbeat, "heartbeat_ms")?,
            heartbeat_timeout: ms(
                raw.heartbeat_timeout_ms,
                d.heartbeat_timeout,
                "heartbeat_timeout_ms",
            )?,
            sdo_timeout: ms(raw.sdo_timeout_ms, d.sdo_timeout, "sdo_timeout_ms")?,
            transition_timeout: ms(
                raw.transition_timeout_ms,
                d.transition_timeout,
                "transition_timeout_ms",
            )?,
            reply_timeout: ms(raw.reply_timeout_ms, d.reply_timeout, "reply_timeout_ms")?,
        };
        if timing.heartbeat.as_millis() > u128::from(u16::MAX) {
            return Err(bad("heartbeat_ms must fit in 0x1017 (at most 65535)"));
        }
        if timing.heartbeat_timeout <= timing.heartbeat {
            return Err(bad(format!(
                "heartbeat_timeout_ms ({}) must exceed heartbeat_ms ({})",
                timing.heartbeat_timeout.as_millis(),
                timing.heartbeat.as_millis()
            )));
        }
        let emulator = match raw.emulator {
            None => None,
            Some(e) => {
                let dflt = EmulatorSettings::default();
                let tick = e.tick_ms.unwrap_or(1.0);
                let margin = e.limit_margin.unwrap_or(dflt.limit_margin);
                if !(tick.is_finite() && (0.1..=100.0).contains(&tick)) {
                    return Err(bad(format!(
                        "emulator.tick_ms is {tick}; expected 0.1 to 100"
                    )));
                }
                if !(margin.is_finite() && margin >= 1.0) {
                    return Err(bad(format!(
                        "emulator.limit_margin is {margin}; expected >= 1"
                    )));
                }
                Some(EmulatorSettings {
                    tick: Duration::from_secs_f64(tick / 1000.0),
                    limit_margin: margin,
                })
            }
        };
        let urdf_model = match &raw.urdf {
            Some(u) => Some(ArmModel::from_urdf_file(base_dir.join(u))?),
            None => None,
        };
        if raw.joints.is_empty() {
            return Err(bad(
                "no [[can.joints]]: list one per arm joint, base to tip",
            ));
        }
        if let Some(m) = &urdf_model
            && m.dof() != raw.joints.len()
        {
            return Err(bad(format!(
                "{} joints configured; the URDF's arm `{}` has {} ({})",
                raw.joints.len(),
                m.name,
                m.dof(),
                m.joint_names().join(", ")
            )));
        }
        let mut specs = Vec::new();
        let mut cia402_joints = Vec::new();
        let mut mit_joints = Vec::new();
        let mut used_ids = Vec::<(u16, String)>::new();
        let mut claim = |id: u16, what: String| -> Result<()> {
            if let Some((_, other)) = used_ids.iter().find(|(i, _)| *i == id) {
                return Err(bad(format!("{what} uses id {id}, as does {other}")));
            }
            used_ids.push((id, what));
            Ok(())
        };
        for (i, t) in raw.joints.into_iter().enumerate() {
            let from_urdf = urdf_model.as_ref().map(|m| &m.joints[i]);
            let spec_and_name = |name: &str, lim: RawLimits| -> Result<JointSpec> {
                if let Some(j) = from_urdf
                    && j.name != name
                {
                    return Err(bad(format!(
                        "joint {i} is `{name}`; the URDF's joint {i} is `{}` (list joints base to tip)",
                        j.name
                    )));
                }
                limits_of(name, lim, from_urdf)
            };
            match protocol {
                Protocol::Cia402 => {
                    let j: RawCia402Joint =
                        t.try_into().map_err(|e| bad(format!("joints[{i}]: {e}")))?;
                    let node = crate::canopen::check_node_id(j.node)
                        .map_err(|e| bad(format!("joint `{}`: {e}", j.name)))?;
                    claim(u16::from(node), format!("joint `{}`", j.name))?;
                    let spec = spec_and_name(
                        &j.name,
                        RawLimits {
                            lower: j.lower,
                            upper: j.upper,
                            max_velocity: j.max_velocity,
                            max_acceleration: j.max_acceleration,
                            max_effort: j.max_effort,
                        },
                    )?;
                    let units = if spec.kind == JointKind::Prismatic {
                        Units::linear(j.counts_per_rev * j.gear, j.sign, j.zero_offset)
                    } else {
                        Units::revolute(j.counts_per_rev, j.gear, j.sign, j.zero_offset)
                    }
                    .map_err(|e| bad(format!("joint `{}`: {e}", j.name)))?;
                    for q in [spec.lower, spec.upper] {
                        if q.is_finite() && units.to_counts(q).is_none() {
                            return Err(bad(format!(
                                "joint `{}`: limit {q} {} does not fit in the drive's 32-bit position",
                                j.name,
                                spec.unit()
                            )));
                        }
                    }
                    cia402_joints.push(Cia402Joint {
                        name: j.name,
                        node,
                        units,
                    });
                    specs.push(spec);
                }
                Protocol::Mit => {
                    let j: RawMitJoint =
                        t.try_into().map_err(|e| bad(format!("joints[{i}]: {e}")))?;
                    let model = MitModel::from_name(&j.model).ok_or_else(|| {
                        bad(format!(
                            "joint `{}`: motor model `{}`; expected one of {}",
                            j.name,
                            j.model,
                            MitModel::ALL.map(|m| m.name()).join(", ")
                        ))
                    })?;
                    if j.id == 0 || j.id > 0x7FF {
                        return Err(bad(format!(
                            "joint `{}`: id {} is outside 1..=0x7FF",
                            j.name, j.id
                        )));
                    }
                    let reply_id = j.reply_id.unwrap_or(j.id + 0x10);
                    claim(j.id, format!("joint `{}`", j.name))?;
                    claim(reply_id, format!("joint `{}` (reply)", j.name))?;
                    let kp_ok = (0.0..=crate::mit::KP_MAX).contains(&j.kp);
                    let kd_ok = (0.0..=crate::mit::KD_MAX).contains(&j.kd);
                    if !kp_ok || !kd_ok {
                        return Err(bad(format!(
                            "joint `{}`: kp {} / kd {} outside 0..=500 / 0..=5",
                            j.name, j.kp, j.kd
                        )));
                    }
                    if j.sign != 1 && j.sign != -1 {
                        return Err(bad(format!(
                            "joint `{}`: sign is {}; expected 1 or -1",
                            j.name, j.sign
                        )));
                    }
                    let spec = spec_and_name(
                        &j.name,
                        RawLimits {
                            lower: j.lower,
                            upper: j.upper,
                            max_velocity: j.max_velocity,
                            max_acceleration: j.max_acceleration,
                            max_effort: j.max_effort,
                        },
                    )?;
                    let mj = MitJoint {
                        name: j.name,
                        model,
                        command_id: j.id,
                        reply_id,
                        kp: j.kp,
                        kd: j.kd,
                        sign: f64::from(j.sign),
                        zero_offset: j.zero_offset,
                    };
                    let lim = model.limits();
                    for q in [spec.lower, spec.upper] {
                        if mj.to_motor(q).is_nan() || mj.to_motor(q).abs() > lim.p_max {
                            return Err(bad(format!(
                                "joint `{}`: limit {q} rad maps to motor position {} rad, outside the {} range ±{} rad",
                                mj.name,
                                mj.to_motor(q),
                                model.name(),
                                lim.p_max
                            )));
                        }
                    }
                    if spec.max_velocity > lim.v_max {
                        return Err(bad(format!(
                            "joint `{}`: max_velocity {} rad/s exceeds the {} range ±{} rad/s",
                            mj.name,
                            spec.max_velocity,
                            model.name(),
                            lim.v_max
                        )));
                    }
                    mit_joints.push(mj);
                    specs.push(spec);
                }
            }
        }
        let name = raw
            .name
            .or_else(|| urdf_model.as_ref().map(|m| m.name.clone()))
            .unwrap_or_else(|| "can_arm".to_owned());
        let mut model = ArmModel::new(name, specs)?;
        if let Some(m) = &urdf_model {
            model.urdf_path = m.urdf_path.clone();
            model.base_link = m.base_link.clone();
            model.tip_link = m.tip_link.clone();
            model.tcp_link = m.tcp_link.clone();
        }
        let gripper = match raw.gripper {
            None => None,
            Some(g) => {
                if protocol == Protocol::Mit {
                    return Err(bad("[can.gripper] is supported for CiA 402 arms only"));
                }
                let node = crate::canopen::check_node_id(g.node)
                    .map_err(|e| bad(format!("gripper: {e}")))?;
                claim(u16::from(node), "the gripper".into())?;
                let from = urdf_model.as_ref().and_then(|m| m.gripper.clone());
                let pick = |v: Option<f64>, f: Option<f64>, what: &str| {
                    v.or(f).filter(|x| x.is_finite() && *x > 0.0).ok_or_else(|| {
                        bad(format!("gripper: no positive {what}: give `{what}` or a URDF with a gripper"))
                    })
                };
                let spec = GripperSpec {
                    joints: from.as_ref().map(|s| s.joints.clone()).unwrap_or_default(),
                    max_width: pick(g.max_width, from.as_ref().map(|s| s.max_width), "max_width")?,
                    max_force: pick(g.max_force, from.as_ref().map(|s| s.max_force), "max_force")?,
                    max_speed: pick(g.max_speed, from.as_ref().map(|s| s.max_speed), "max_speed")?,
                };
                let units = Units::linear(g.counts_per_m, 1, 0)
                    .map_err(|e| bad(format!("gripper: {e}")))?;
                model = model.with_gripper(spec);
                Some(GripperAxis { node, units })
            }
        };
        Ok(Self {
            model,
            interface,
            protocol,
            timing,
            emulator,
            cia402_joints,
            mit_joints,
            gripper,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<CanSettings> {
        let t: toml::Table = toml::from_str(s).unwrap();
        CanSettings::from_toml(&t, Path::new("."))
    }

    const JOINT: &str = r#"
        [[joints]]
        name = "j1"
        node = 1
        counts_per_rev = 4096
        lower = -1.0
        upper = 1.0
        max_velocity = 1.0
        max_acceleration = 2.0
        max_effort = 10.0
    "#;

    #[test]
    fn a_missing_interface_is_a_configuration_error_that_says_so() {
        let e = parse(JOINT).unwrap_err();
        assert_eq!(e.kind(), robot_interface::ErrorKind::Configuration);
        assert!(e.to_string().contains("interface"), "{e}");
    }

    #[test]
    fn inline_limits_units_and_duplicates_are_checked() {
        let ok = parse(&format!("interface = \"virtual\"\n{JOINT}")).unwrap();
        assert_eq!(ok.model.dof(), 1);
        assert_eq!(ok.cia402_joints[0].node, 1);
        let dup = parse(&format!(
            "interface = \"virtual\"\n{JOINT}{}",
            JOINT.replace("j1", "j2")
        ))
        .unwrap_err();
        assert!(dup.to_string().contains("uses id 1"), "{dup}");
        let bad_node = parse(&format!(
            "interface = \"virtual\"\n{}",
            JOINT.replace("node = 1", "node = 200")
        ))
        .unwrap_err();
        assert!(bad_node.to_string().contains("200"), "{bad_node}");
        let no_limit = parse(&format!(
            "interface = \"virtual\"\n{}",
            JOINT.replace("lower = -1.0", "")
        ))
        .unwrap_err();
        assert!(no_limit.to_string().contains("lower"), "{no_limit}");
        let unknown = parse(&format!("interface = \"virtual\"\nbogus = 1\n{JOINT}")).unwrap_err();
        assert!(unknown.to_string().contains("bogus"), "{unknown}");
    }

    #[test]
    fn mit_limits_must_fit_the_motor_range() {
        let s = r#"
            interface = "virtual"
            protocol = "mit"
            [[joints]]
            name = "j1"
            model = "DM4310"
            id = 1
            kp = 20.0
            kd = 1.0
            lower = -20.0
            upper = 1.0
            max_velocity = 1.0
            max_acceleration = 2.0
            max_effort = 5.0
        "#;
        let e = parse(s).unwrap_err();
        assert!(e.to_string().contains("±12.5"), "{e}");
        let ok = parse(&s.replace("-20.0", "-2.0")).unwrap();
        assert_eq!(ok.mit_joints[0].reply_id, 0x11);
    }
}
