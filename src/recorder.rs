//! [`Recorder`]: a [`RobotInterface`] wrapper that keeps a log of what went
//! through it, for reports, plots and MCAP recordings.
//!
//! Put it next to the backend, under the safety stack
//! (`SafetyBuilder::new(Recorder::new(backend)).build()`), so it logs the
//! commands that reached the backend and the states the backend measured.
//! After every command it reads the backend's joint state once, so each
//! logged command is followed by the state it produced, stamped with the
//! robot's clock (`JointState::timestamp`: simulated time on the simulator
//! and the mock).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use robot_interface::{
    ArmModel, CameraFrame, GripperCommand, GripperState, JointPositions, JointState, MotionOptions,
    MotionOutcome, Result, RobotInterface, RobotStatus, async_trait,
};

/// One logged item, stamped with the robot's clock.
#[derive(Debug, Clone, PartialEq)]
pub enum Entry {
    /// A measured joint state.
    State {
        /// Robot time.
        time: Duration,
        /// Joint positions, rad or m, base to tip.
        positions: Vec<f64>,
        /// Joint velocities, rad/s or m/s.
        velocities: Vec<f64>,
        /// Joint efforts, N·m or N, when the backend reports them.
        efforts: Option<Vec<f64>>,
    },
    /// A `servo_joints` set-point that reached the backend.
    Servo {
        /// Robot time before the set-point was sent.
        time: Duration,
        /// The set-point.
        positions: Vec<f64>,
    },
    /// A `move_joints` target that reached the backend.
    Move {
        /// Robot time before the motion began.
        time: Duration,
        /// The target.
        positions: Vec<f64>,
        /// The motion's options.
        options: MotionOptions,
    },
    /// A gripper command and the state it ended in.
    Gripper {
        /// Robot time after the command returned.
        time: Duration,
        /// The command.
        command: GripperCommand,
        /// The state it returned, or why it failed.
        state: std::result::Result<GripperState, String>,
    },
    /// A camera frame that was read.
    Camera {
        /// Robot time when the frame was read.
        time: Duration,
        /// The frame.
        frame: Arc<CameraFrame>,
    },
}

impl Entry {
    /// When it happened, on the robot's clock.
    pub fn time(&self) -> Duration {
        match self {
            Entry::State { time, .. }
            | Entry::Servo { time, .. }
            | Entry::Move { time, .. }
            | Entry::Gripper { time, .. }
            | Entry::Camera { time, .. } => *time,
        }
    }
}

/// What a [`Recorder`] logged, in call order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// The entries, in the order the calls happened.
    pub entries: Vec<Entry>,
}

impl Recording {
    /// The measured joint states as `(time, positions)`, in order.
    pub fn states(&self) -> impl Iterator<Item = (Duration, &[f64])> {
        self.entries.iter().filter_map(|e| match e {
            Entry::State {
                time, positions, ..
            } => Some((*time, positions.as_slice())),
            _ => None,
        })
    }
}

/// Logs the commands, states, gripper results and camera frames that pass
/// through it; otherwise behaves exactly like the robot it wraps.
pub struct Recorder<R> {
    inner: R,
    log: Arc<Mutex<Recording>>,
    record_camera: bool,
}

impl<R: std::fmt::Debug> std::fmt::Debug for Recorder<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("inner", &self.inner)
            .finish_non_exhaustive()
    }
}

impl<R: RobotInterface> Recorder<R> {
    /// A recorder around `inner`, logging camera frames too.
    pub fn new(inner: R) -> Self {
        Self {
            inner,
            log: Arc::default(),
            record_camera: true,
        }
    }

    /// Whether camera frames are kept in the log (they are large).
    pub fn record_camera(mut self, on: bool) -> Self {
        self.record_camera = on;
        self
    }

    /// The wrapped robot.
    pub fn get_ref(&self) -> &R {
        &self.inner
    }

    /// The wrapped robot, mutably.
    pub fn get_mut(&mut self) -> &mut R {
        &mut self.inner
    }

    /// The wrapped robot, dropping the log.
    pub fn into_inner(self) -> R {
        self.inner
    }

    /// Takes what was logged so far, leaving the log empty.
    pub fn take_recording(&self) -> Recording {
        std::mem::take(&mut *self.lock())
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Recording> {
        self.log.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn push(&self, e: Entry) {
        self.lock().entries.push(e);
    }

    /// Reads the backend's state and logs it; returns its time (zero when
    /// the state cannot be read, e.g. before `connect()`).
    async fn sample(&self) -> Duration {
        match self.inner.get_joint_state().await {
            Ok(s) => {
                let time = s.timestamp;
                self.push(state_entry(&s));
                time
            }
            Err(_) => Duration::ZERO,
        }
    }

    async fn now(&self) -> Duration {
        self.inner
            .get_joint_state()
            .await
            .map(|s| s.timestamp)
            .unwrap_or_default()
    }
}

fn state_entry(s: &JointState) -> Entry {
    Entry::State {
        time: s.timestamp,
        positions: s.positions.as_slice().to_vec(),
        velocities: s.velocities.clone(),
        efforts: s.efforts.clone(),
    }
}

#[async_trait]
impl<R: RobotInterface> RobotInterface for Recorder<R> {
    async fn connect(&self) -> Result<()> {
        self.inner.connect().await?;
        self.sample().await;
        Ok(())
    }

    async fn disconnect(&self) -> Result<()> {
        self.inner.disconnect().await
    }

    fn model(&self) -> &ArmModel {
        self.inner.model()
    }

    async fn get_joint_positions(&self) -> Result<JointPositions> {
        self.inner.get_joint_positions().await
    }

    async fn get_joint_state(&self) -> Result<JointState> {
        self.inner.get_joint_state().await
    }

    async fn move_joints(
        &self,
        target: &JointPositions,
        options: &MotionOptions,
    ) -> Result<MotionOutcome> {
        let time = self.now().await;
        self.push(Entry::Move {
            time,
            positions: target.as_slice().to_vec(),
            options: options.clone(),
        });
        let out = self.inner.move_joints(target, options).await;
        self.sample().await;
        out
    }

    async fn servo_joints(&self, setpoint: &JointPositions) -> Result<()> {
        let time = self.now().await;
        self.push(Entry::Servo {
            time,
            positions: setpoint.as_slice().to_vec(),
        });
        let out = self.inner.servo_joints(setpoint).await;
        self.sample().await;
        out
    }

    async fn stop(&self) -> Result<()> {
        let out = self.inner.stop().await;
        self.sample().await;
        out
    }

    async fn emergency_stop(&self) -> Result<()> {
        let out = self.inner.emergency_stop().await;
        self.sample().await;
        out
    }

    async fn reset(&self) -> Result<()> {
        self.inner.reset().await
    }

    async fn control_gripper(&self, command: GripperCommand) -> Result<GripperState> {
        let out = self.inner.control_gripper(command).await;
        let time = self.sample().await;
        self.push(Entry::Gripper {
            time,
            command,
            state: out.clone().map_err(|e| e.to_string()),
        });
        out
    }

    async fn get_camera_image(&self) -> Result<CameraFrame> {
        let frame = self.inner.get_camera_image().await?;
        if self.record_camera {
            let time = self.now().await;
            self.push(Entry::Camera {
                time,
                frame: Arc::new(frame.clone()),
            });
        }
        Ok(frame)
    }

    async fn status(&self) -> Result<RobotStatus> {
        self.inner.status().await
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_interface::MockRobot;

    #[tokio::test(start_paused = true)]
    async fn logs_each_set_point_followed_by_the_state_it_produced() {
        let robot = Recorder::new(MockRobot::six_axis());
        robot.connect().await.unwrap();
        let q = robot
            .model()
            .positions(vec![0.1, -0.2, 0.3, 0.0, 0.5, 0.0])
            .unwrap();
        tokio::time::sleep(Duration::from_millis(8)).await;
        robot.servo_joints(&q).await.unwrap();
        let rec = robot.take_recording();
        assert!(matches!(rec.entries[0], Entry::State { .. }));
        match &rec.entries[1] {
            Entry::Servo { positions, .. } => assert_eq!(positions, q.as_slice()),
            other => panic!("expected a set-point, got {other:?}"),
        }
        let last = rec.states().last().unwrap();
        assert_eq!(last.1, q.as_slice());
        assert!(last.0 > rec.entries[1].time());
        assert!(robot.take_recording().entries.is_empty());
    }
}
