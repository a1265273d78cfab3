//! MCAP recordings of a run, and `armkit replay`.
//!
//! Every message is JSON with a JSON schema, which Foxglove reads; times are
//! the robot's clock (simulated time), in nanoseconds. Topics:
//!
//! | Topic | Schema | What |
//! |---|---|---|
//! | `/joint_states` | `armkit.JointState` | measured positions, velocities, efforts |
//! | `/joint_commands` | `armkit.JointCommand` | servo set-points and move targets that reached the backend |
//! | `/gripper` | `armkit.Gripper` | each gripper command and the state it ended in |
//! | `/camera/rgb`, `/camera/depth`, `/camera/segmentation` | `foxglove.CompressedImage` | camera frames, PNG (depth and segmentation colourized) |
//! | `/events` | `foxglove.Log` | task events as log lines |
//! | `/task_events` | `armkit.TaskEvent` | task events as the scheduler's JSON |
//!
//! `/joint_commands` carries the arm's URDF (`urdf`) and joint names
//! (`joints`) in its channel metadata, for replay. Chunks are uncompressed
//! (the crate's zstd and lz4 features pull C code).

use std::collections::BTreeMap;
use std::io::{BufWriter, Cursor};
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{Value, json};

use super::report::RunMeta;
use super::{CliError, EXIT_TASK_FAILED, ReplayArgs};
use crate::recorder::Entry;
use crate::scenarios::ScenarioRun;
use crate::{GripperCommand, MotionOptions, RobotInterface};
use scheduler::EventRecord;

fn err(path: &Path, e: impl std::fmt::Display) -> CliError {
    CliError::new(format!("cannot write recording {}: {e}", path.display()))
}

/// Checks that `path` can be created (before a long run).
///
/// # Errors
/// Naming the file when it cannot be created.
pub fn check_writable(path: &Path) -> Result<(), CliError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| err(path, e))?;
    }
    std::fs::File::create(path).map_err(|e| err(path, e))?;
    Ok(())
}

fn stamp(t: Duration) -> Value {
    json!({ "sec": t.as_secs(), "nsec": t.subsec_nanos() })
}

fn nanos(t: Duration) -> u64 {
    u64::try_from(t.as_nanos()).unwrap_or(u64::MAX)
}

const TIME_SCHEMA: &str = r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0}}}"#;

fn schema(properties: &str) -> String {
    format!(r#"{{"type":"object","properties":{{"timestamp":{TIME_SCHEMA},{properties}}}}}"#)
}

fn number_array() -> &'static str {
    r#"{"type":"array","items":{"type":"number"}}"#
}

/// Standard base64 (RFC 4648, with padding): how Foxglove's JSON encoding
/// carries `bytes` fields.
pub fn base64(data: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(data.len().div_ceil(3) * 4);
    for chunk in data.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for (k, shift) in [18, 12, 6, 0].into_iter().enumerate() {
            if k <= chunk.len() {
                out.push(char::from(ALPHABET[((n >> shift) & 63) as usize]));
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn png_bytes(width: u32, height: u32, rgb: Vec<u8>) -> Option<Vec<u8>> {
    let img = image::RgbImage::from_raw(width, height, rgb)?;
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).ok()?;
    Some(out.into_inner())
}

/// The URDF path as stored: relative to the shipped assets when it is one of
/// them, so a recording replays from another checkout.
fn stored_urdf(urdf: &Path) -> String {
    let assets = crate::sim::assets_dir();
    let canon = |p: &Path| p.canonicalize().unwrap_or_else(|_| p.to_path_buf());
    match canon(urdf).strip_prefix(canon(&assets)) {
        Ok(rel) => format!("assets:{}", rel.display()),
        Err(_) => urdf.display().to_string(),
    }
}

fn resolve_urdf(stored: &str) -> PathBuf {
    match stored.strip_prefix("assets:") {
        Some(rel) => crate::sim::assets_dir().join(rel),
        None => PathBuf::from(stored),
    }
}

struct Out<'a> {
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    path: &'a Path,
    sequence: u32,
    queue: Vec<(Duration, u16, Value)>,
}

impl Out<'_> {
    fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<u16, CliError> {
        let path = self.path;
        let id = self
            .writer
            .add_schema(schema_name, "jsonschema", schema.as_bytes())
            .map_err(|e| err(path, e))?;
        self.writer
            .add_channel(id, topic, "json", &metadata)
            .map_err(|e| err(path, e))
    }

    fn message(&mut self, channel: u16, time: Duration, value: Value) -> Result<(), CliError> {
        self.queue.push((time, channel, value));
        Ok(())
    }

    /// Writes the queued messages in time order (stable, so a command stays
    /// before the state it produced at the same time).
    fn flush(&mut self) -> Result<(), CliError> {
        let mut queue = std::mem::take(&mut self.queue);
        queue.sort_by_key(|(t, _, _)| *t);
        for (time, channel, value) in queue {
            self.write(channel, time, &value)?;
        }
        Ok(())
    }

    fn write(&mut self, channel: u16, time: Duration, value: &Value) -> Result<(), CliError> {
        self.sequence += 1;
        let data = serde_json::to_vec(value).map_err(|e| err(self.path, e))?;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: nanos(time),
            publish_time: nanos(time),
        };
        let path = self.path;
        self.writer
            .write_to_known_channel(&header, &data)
            .map_err(|e| err(path, e))
    }
}

/// Writes a run's recording and events to `path` as MCAP.
///
/// # Errors
/// Naming the file when it cannot be written.
pub fn write_recording(
    path: &Path,
    meta: &RunMeta,
    run: &ScenarioRun,
    events: &[EventRecord],
) -> Result<(), CliError> {
    let file = std::fs::File::create(path).map_err(|e| err(path, e))?;
    let writer = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .create(BufWriter::new(file))
        .map_err(|e| err(path, e))?;
    let mut out = Out {
        writer,
        path,
        sequence: 0,
        queue: Vec::new(),
    };
    let names = &run.joint_names;
    let states = out.channel(
        "/joint_states",
        "armkit.JointState",
        &schema(&format!(
            r#""name":{{"type":"array","items":{{"type":"string"}}}},"position":{a},"velocity":{a},"effort":{a}"#,
            a = number_array()
        )),
        BTreeMap::new(),
    )?;
    let mut command_meta = BTreeMap::new();
    command_meta.insert("urdf".to_owned(), stored_urdf(&run.arm_urdf));
    command_meta.insert("joints".to_owned(), names.join(","));
    let commands = out.channel(
        "/joint_commands",
        "armkit.JointCommand",
        &schema(&format!(
            r#""kind":{{"type":"string","enum":["servo","move"]}},"name":{{"type":"array","items":{{"type":"string"}}}},"position":{a},"options":{{"type":"object"}}"#,
            a = number_array()
        )),
        command_meta,
    )?;
    let gripper = out.channel(
        "/gripper",
        "armkit.Gripper",
        &schema(r#""command":{"type":"object"},"state":{"type":["object","null"]},"error":{"type":["string","null"]}"#),
        BTreeMap::new(),
    )?;
    let image_schema = schema(
        r#""frame_id":{"type":"string"},"format":{"type":"string"},"data":{"type":"string","contentEncoding":"base64"}"#,
    );
    let rgb = out.channel(
        "/camera/rgb",
        "foxglove.CompressedImage",
        &image_schema,
        BTreeMap::new(),
    )?;
    let depth = out.channel(
        "/camera/depth",
        "foxglove.CompressedImage",
        &image_schema,
        BTreeMap::new(),
    )?;
    let seg = out.channel(
        "/camera/segmentation",
        "foxglove.CompressedImage",
        &image_schema,
        BTreeMap::new(),
    )?;
    let log = out.channel(
        "/events",
        "foxglove.Log",
        &schema(r#""level":{"type":"integer"},"message":{"type":"string"},"name":{"type":"string"},"file":{"type":"string"},"line":{"type":"integer"}"#),
        BTreeMap::new(),
    )?;
    let task_events = out.channel(
        "/task_events",
        "armkit.TaskEvent",
        r#"{"type":"object","properties":{"elapsed_s":{"type":"number"},"robot_time_s":{"type":["number","null"]},"event":{"type":"string"}}}"#,
        BTreeMap::new(),
    )?;

    for e in &run.recording.entries {
        match e {
            Entry::State {
                time,
                positions,
                velocities,
                efforts,
            } => out.message(
                states,
                *time,
                json!({"timestamp": stamp(*time), "name": names, "position": positions,
                        "velocity": velocities, "effort": efforts.clone().unwrap_or_default()}),
            )?,
            Entry::Servo { time, positions } => out.message(
                commands,
                *time,
                json!({"timestamp": stamp(*time), "kind": "servo", "name": names, "position": positions}),
            )?,
            Entry::Move {
                time,
                positions,
                options,
            } => out.message(
                commands,
                *time,
                json!({"timestamp": stamp(*time), "kind": "move", "name": names,
                        "position": positions, "options": options}),
            )?,
            Entry::Gripper {
                time,
                command,
                state,
            } => out.message(
                gripper,
                *time,
                json!({"timestamp": stamp(*time), "command": command,
                        "state": state.as_ref().ok(), "error": state.as_ref().err()}),
            )?,
            Entry::Camera { time, frame } => {
                let (w, h) = (frame.width, frame.height);
                let mut images = vec![(rgb, frame.rgb.clone())];
                if let Some(d) = &frame.depth {
                    images.push((depth, crate::sim::render::depth_to_rgb(d)));
                }
                if let Some(s) = &frame.segmentation {
                    images.push((
                        seg,
                        s.iter().flat_map(|&id| crate::sim::png::id_color(id)).collect(),
                    ));
                }
                for (channel, pixels) in images {
                    if let Some(png) = png_bytes(w, h, pixels) {
                        out.message(
                            channel,
                            *time,
                            json!({"timestamp": stamp(*time), "frame_id": "camera",
                                    "format": "png", "data": base64(&png)}),
                        )?;
                    }
                }
            }
        }
    }
    for r in events {
        let t = Duration::from_secs_f64(r.robot_time_s.unwrap_or(r.elapsed_s).max(0.0));
        let level = if r.event.is_failure() { 3 } else { 2 };
        let text = serde_json::to_value(r).unwrap_or(Value::Null);
        let line = event_line(&text);
        out.message(
            log,
            t,
            json!({"timestamp": stamp(t), "level": level, "message": line,
                    "name": meta.task, "file": "", "line": 0}),
        )?;
        out.message(task_events, t, text)?;
    }
    out.flush()?;
    let mut metadata = BTreeMap::new();
    metadata.insert("task".to_owned(), meta.task.clone());
    metadata.insert("scene".to_owned(), meta.scene.clone());
    metadata.insert(
        "seed".to_owned(),
        meta.seed.map(|s| s.to_string()).unwrap_or_default(),
    );
    metadata.insert("backend".to_owned(), meta.backend.clone());
    metadata.insert("success".to_owned(), run.success.to_string());
    out.writer
        .write_metadata(&mcap::records::Metadata {
            name: "armkit.run".into(),
            metadata,
        })
        .map_err(|e| err(path, e))?;
    out.writer.finish().map_err(|e| err(path, e))?;
    Ok(())
}

/// One event as a log line: `StepFailed step=grasp red attempt=1 reason=...`.
fn event_line(v: &Value) -> String {
    let mut line = v["event"].as_str().unwrap_or("event").to_owned();
    if let Some(map) = v.as_object() {
        for (k, x) in map {
            if matches!(k.as_str(), "event" | "elapsed_s" | "robot_time_s") {
                continue;
            }
            match x {
                Value::String(s) => line.push_str(&format!(" {k}={s}")),
                other => line.push_str(&format!(" {k}={other}")),
            }
        }
    }
    line
}

/// A recorded message, decoded.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    /// The topic.
    pub topic: String,
    /// The schema's name.
    pub schema: Option<String>,
    /// Log time.
    pub time: Duration,
    /// The JSON message.
    pub value: Value,
}

/// Each topic's channel metadata.
pub type ChannelMetadata = BTreeMap<String, BTreeMap<String, String>>;

/// Reads every message of an MCAP file (written by [`write_recording`] or
/// any JSON-encoded recording), with the channel metadata by topic.
///
/// # Errors
/// A file that cannot be read or is not valid MCAP, naming it.
pub fn read_recording(path: &Path) -> Result<(Vec<Recorded>, ChannelMetadata), CliError> {
    let bad = |e: &dyn std::fmt::Display| {
        CliError::new(format!("cannot read recording {}: {e}", path.display()))
    };
    let bytes = std::fs::read(path).map_err(|e| bad(&e))?;
    let mut messages = Vec::new();
    let mut channels = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).map_err(|e| bad(&e))? {
        let m = m.map_err(|e| bad(&e))?;
        let topic = m.channel.topic.clone();
        channels
            .entry(topic.clone())
            .or_insert_with(|| m.channel.metadata.clone());
        if m.channel.message_encoding != "json" {
            continue;
        }
        let value: Value = serde_json::from_slice(&m.data).map_err(|e| bad(&e))?;
        messages.push(Recorded {
            topic,
            schema: m.channel.schema.as_ref().map(|s| s.name.clone()),
            time: Duration::from_nanos(m.log_time),
            value,
        });
    }
    Ok((messages, channels))
}

/// Where a replay diverged from the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayReport {
    /// Joint commands played.
    pub commands: usize,
    /// Gripper commands played.
    pub gripper_commands: usize,
    /// States compared.
    pub compared: usize,
    /// Per joint: name, the largest divergence, and the recorded time of it.
    pub max_divergence: Vec<(String, f64, Duration)>,
    /// The first recorded time at which any joint diverged by more than the
    /// tolerance, with the joint and the divergence.
    pub first_over: Option<(Duration, String, f64)>,
    /// How many compared states diverged by more than the tolerance.
    pub over: usize,
}

fn floats(v: &Value) -> Option<Vec<f64>> {
    v.as_array()?.iter().map(Value::as_f64).collect()
}

/// Plays the commands of a recording through a [`MockRobot`](crate::MockRobot)
/// of the recorded arm, at the recorded times, and compares the mock's joint
/// positions after each command with the state recorded after it.
///
/// Run it on a paused tokio clock: the mock's time follows tokio's.
///
/// # Errors
/// A recording without `/joint_commands`, an arm URDF that cannot be
/// loaded, or a command the mock refuses.
pub async fn replay(path: &Path, tolerance: f64) -> Result<ReplayReport, CliError> {
    let (messages, channels) = read_recording(path)?;
    let meta = channels.get("/joint_commands").ok_or_else(|| {
        CliError::new(format!(
            "recording {} has no /joint_commands channel: was it made with `armkit run --record`?",
            path.display()
        ))
    })?;
    let urdf = resolve_urdf(meta.get("urdf").map(String::as_str).unwrap_or_default());
    let model = crate::ArmModel::from_urdf_file(&urdf)?;
    let names: Vec<String> = model.joints.iter().map(|j| j.name.clone()).collect();
    let robot = crate::MockRobot::new(model);
    robot.connect().await?;
    let mut report = ReplayReport {
        commands: 0,
        gripper_commands: 0,
        compared: 0,
        max_divergence: names
            .iter()
            .map(|n| (n.clone(), 0.0, Duration::ZERO))
            .collect(),
        first_over: None,
        over: 0,
    };
    // Start where the recording starts.
    let first_state = messages
        .iter()
        .find(|m| m.topic == "/joint_states")
        .and_then(|m| floats(&m.value["position"]));
    if let Some(q) = first_state {
        robot.set_positions(&robot.model().positions(q)?)?;
    }
    let start = tokio::time::Instant::now();
    let t0 = messages.first().map_or(Duration::ZERO, |m| m.time);
    let mut pending_compare = false;
    for m in &messages {
        match m.topic.as_str() {
            "/joint_commands" => {
                let q = floats(&m.value["position"]).ok_or_else(|| {
                    CliError::new(format!(
                        "{}: a /joint_commands message has no position array",
                        path.display()
                    ))
                })?;
                tokio::time::sleep_until(start + m.time.saturating_sub(t0)).await;
                let target = robot.model().positions(q)?;
                if m.value["kind"] == "move" {
                    let options: MotionOptions =
                        serde_json::from_value(m.value["options"].clone()).unwrap_or_default();
                    robot.move_joints(&target, &options).await?;
                } else {
                    robot.servo_joints(&target).await?;
                }
                report.commands += 1;
                pending_compare = true;
            }
            "/gripper" => {
                if let Ok(command) =
                    serde_json::from_value::<GripperCommand>(m.value["command"].clone())
                {
                    // The mock grips nothing the simulator did; its refusal
                    // is not a divergence of the arm.
                    let _ = robot.control_gripper(command).await;
                    report.gripper_commands += 1;
                }
            }
            "/joint_states" if pending_compare => {
                pending_compare = false;
                let Some(recorded) = floats(&m.value["position"]) else {
                    continue;
                };
                let replayed = robot.get_joint_positions().await?;
                report.compared += 1;
                let mut worst: Option<(usize, f64)> = None;
                for (i, (a, b)) in replayed.as_slice().iter().zip(&recorded).enumerate() {
                    let d = (a - b).abs();
                    if let Some(slot) = report.max_divergence.get_mut(i)
                        && d > slot.1
                    {
                        slot.1 = d;
                        slot.2 = m.time;
                    }
                    if worst.is_none_or(|(_, w)| d > w) {
                        worst = Some((i, d));
                    }
                }
                if let Some((i, d)) = worst.filter(|&(_, d)| d > tolerance) {
                    report.over += 1;
                    if report.first_over.is_none() {
                        report.first_over = Some((m.time, names[i].clone(), d));
                    }
                }
            }
            _ => {}
        }
    }
    Ok(report)
}

/// `armkit replay FILE.mcap`: prints the replay's divergence; exit code
/// [`EXIT_TASK_FAILED`] when any state diverged beyond `--tolerance`.
///
/// # Errors
/// As [`replay`].
pub fn replay_command(args: &ReplayArgs) -> Result<i32, CliError> {
    if !(args.tolerance.is_finite() && args.tolerance > 0.0) {
        return Err(CliError::new(format!(
            "--tolerance {} must be a positive number of radians",
            args.tolerance
        )));
    }
    let rt = super::runtime(true)?;
    let r = rt.block_on(replay(&args.file, args.tolerance))?;
    println!(
        "replayed {} joint commands and {} gripper commands from {} on the mock backend; \
         compared {} states",
        r.commands,
        r.gripper_commands,
        args.file.display(),
        r.compared
    );
    for (name, d, t) in &r.max_divergence {
        println!(
            "  {name:<24} max divergence {d:.4} at t = {:.3} s",
            t.as_secs_f64()
        );
    }
    match &r.first_over {
        Some((t, joint, d)) => {
            println!(
                "diverged beyond {} in {} of {} states; first at t = {:.3} s ({joint}: {d:.4})",
                args.tolerance,
                r.over,
                r.compared,
                t.as_secs_f64()
            );
            Ok(EXIT_TASK_FAILED)
        }
        None => {
            println!("no state diverged beyond {}", args.tolerance);
            Ok(0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648_vectors() {
        for (plain, coded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), coded);
        }
    }
}
