//! Skills: the units of work a task's steps run, and how they fail.

use std::fmt;
use std::future::Future;
use std::marker::PhantomData;
use std::pin::Pin;
use std::time::Duration;

use robot_interface::{ErrorKind, RobotError, async_trait};
use serde::{Serialize, Serializer};

/// A boxed, `Send` future borrowing for `'a`: what an [`FnSkill`] closure
/// returns.
pub type BoxFuture<'a, T> = Pin<Box<dyn Future<Output = T> + Send + 'a>>;

/// One thing a robot can do: home, locate an object, grasp, place, ...
///
/// `C` is the task's context type, chosen by the application: whatever the
/// skills share (the robot, a planner, a detector, the last detected pose).
/// A skill gets it mutably for the duration of one attempt; the scheduler
/// gets it back between attempts (for events, recovery, stopping the robot).
///
/// # Cancellation safety
///
/// The scheduler drops a running skill's future when the step times out, is
/// cancelled or is emergency-stopped, and then stops the robot itself. A
/// skill must therefore leave `ctx` consistent at every `.await` (write
/// results into it only once they are complete) and must not rely on code
/// after an `.await` running to clean up the arm.
///
/// Implement it with [`async_trait`](robot_interface::async_trait) (re-exported
/// by this crate), or wrap a closure in an [`FnSkill`].
#[async_trait]
pub trait Skill<C: Send>: Send + Sync {
    /// The skill's name, used for its step's default name, in events and in
    /// reports, e.g. `Grasp` or `MoveToNamed(home)`.
    fn name(&self) -> String;

    /// Runs the skill once.
    ///
    /// # Errors
    /// A [`SkillError`] saying why it did not succeed; the scheduler decides
    /// from [`SkillError::is_retryable`] whether to retry.
    async fn run(&self, ctx: &mut C) -> Result<(), SkillError>;
}

/// A skill made from a closure, for tests and small apps.
///
/// The closure gets the context and returns a boxed future borrowing it:
///
/// ```
/// use std::sync::Arc;
/// use robot_interface::{MockRobot, RobotInterface};
/// use scheduler::{FnSkill, SkillError};
///
/// let open = FnSkill::new("open gripper", |robot: &mut Arc<MockRobot>| {
///     Box::pin(async move {
///         robot.control_gripper(robot_interface::GripperCommand::Open).await?;
///         Ok::<(), SkillError>(())
///     })
/// });
/// # let _ = open;
/// ```
pub struct FnSkill<C, F> {
    name: String,
    f: F,
    _ctx: PhantomData<fn(&mut C)>,
}

impl<C, F> FnSkill<C, F>
where
    C: Send,
    F: for<'a> Fn(&'a mut C) -> BoxFuture<'a, Result<(), SkillError>> + Send + Sync,
{
    /// A skill named `name` that runs `f`.
    pub fn new(name: impl Into<String>, f: F) -> Self {
        Self {
            name: name.into(),
            f,
            _ctx: PhantomData,
        }
    }
}

impl<C, F> fmt::Debug for FnSkill<C, F> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("FnSkill").field("name", &self.name).finish()
    }
}

#[async_trait]
impl<C, F> Skill<C> for FnSkill<C, F>
where
    C: Send,
    F: for<'a> Fn(&'a mut C) -> BoxFuture<'a, Result<(), SkillError>> + Send + Sync,
{
    fn name(&self) -> String {
        self.name.clone()
    }

    async fn run(&self, ctx: &mut C) -> Result<(), SkillError> {
        (self.f)(ctx).await
    }
}

/// Why a skill (or a step) did not succeed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SkillError {
    /// The robot refused or failed a command.
    #[error(transparent)]
    Robot(#[from] RobotError),

    /// A check failed in a way a retry may fix, e.g. "the gripper holds
    /// nothing" or "no cup detected".
    #[error("{reason}")]
    Failed {
        /// What was wrong, naming the thing involved.
        reason: String,
    },

    /// A check failed in a way no retry fixes, e.g. "no named pose `hom`":
    /// the step is not retried and its `on_failure` transition is followed.
    #[error("{reason}")]
    Fatal {
        /// What was wrong, naming the thing involved.
        reason: String,
    },

    /// The step's attempt (or its recovery) ran out of time; the scheduler
    /// stopped the robot.
    #[error("timed out after {after:?}")]
    Timeout {
        /// The time limit that expired, on tokio's clock.
        after: Duration,
    },

    /// The task was cancelled while this ran.
    #[error("cancelled")]
    Cancelled,

    /// An emergency stop was requested or is active.
    #[error("emergency stop")]
    EmergencyStopped,
}

impl SkillError {
    /// Shorthand for [`SkillError::Failed`].
    pub fn failed(reason: impl Into<String>) -> Self {
        SkillError::Failed {
            reason: reason.into(),
        }
    }

    /// Shorthand for [`SkillError::Fatal`].
    pub fn fatal(reason: impl Into<String>) -> Self {
        SkillError::Fatal {
            reason: reason.into(),
        }
    }

    /// Prefixes a failure's reason with what was being done (`"tipping the
    /// scoop: ..."`); a robot error is left as it is.
    pub fn context(self, doing: &str) -> Self {
        match self {
            SkillError::Failed { reason } => SkillError::Failed {
                reason: format!("{doing}: {reason}"),
            },
            SkillError::Fatal { reason } => SkillError::Fatal {
                reason: format!("{doing}: {reason}"),
            },
            other => other,
        }
    }

    /// Whether this is an emergency stop: [`SkillError::EmergencyStopped`] or
    /// a [`RobotError`] of kind [`ErrorKind::EmergencyStopped`].
    pub fn is_emergency_stop(&self) -> bool {
        match self {
            SkillError::EmergencyStopped => true,
            SkillError::Robot(e) => e.kind() == ErrorKind::EmergencyStopped,
            _ => false,
        }
    }

    /// Whether a retry of the step may succeed.
    ///
    /// Never for an emergency stop, a cancellation, a [`Fatal`](Self::Fatal)
    /// failure, or a robot error of kind `Configuration` or `Unsupported`;
    /// always otherwise (including robot timeouts, limit violations and
    /// device faults, which a recovery skill may clear).
    pub fn is_retryable(&self) -> bool {
        match self {
            SkillError::Robot(e) => !matches!(
                e.kind(),
                ErrorKind::EmergencyStopped | ErrorKind::Configuration | ErrorKind::Unsupported
            ),
            SkillError::Failed { .. } | SkillError::Timeout { .. } => true,
            SkillError::Fatal { .. } | SkillError::Cancelled | SkillError::EmergencyStopped => {
                false
            }
        }
    }

    /// The kind of failure, for events and for code that reacts to it.
    pub fn kind(&self) -> FailureKind {
        match self {
            _ if self.is_emergency_stop() => FailureKind::EmergencyStopped,
            SkillError::Robot(e) => FailureKind::Robot(e.kind()),
            SkillError::Failed { .. } => FailureKind::Failed,
            SkillError::Fatal { .. } => FailureKind::Fatal,
            SkillError::Timeout { .. } => FailureKind::Timeout,
            SkillError::Cancelled => FailureKind::Cancelled,
            SkillError::EmergencyStopped => FailureKind::EmergencyStopped,
        }
    }
}

/// The kind of a [`SkillError`], as carried by
/// [`Event::StepFailed`](crate::Event::StepFailed).
///
/// It serializes (and displays) as a short snake-case string: `failed`,
/// `fatal`, `timeout`, `cancelled`, `emergency_stopped`, or `robot.` followed
/// by the robot error's kind, e.g. `robot.limit_violation`. A robot error of
/// kind `EmergencyStopped` is `emergency_stopped`, like the scheduler's own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum FailureKind {
    /// A [`RobotError`] of this kind (never `EmergencyStopped`).
    Robot(ErrorKind),
    /// [`SkillError::Failed`].
    Failed,
    /// [`SkillError::Fatal`].
    Fatal,
    /// [`SkillError::Timeout`]: the step's own time limit.
    Timeout,
    /// [`SkillError::Cancelled`].
    Cancelled,
    /// An emergency stop, requested or reported by the robot.
    EmergencyStopped,
}

impl fmt::Display for FailureKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FailureKind::Robot(k) => write!(f, "robot.{}", k.to_string().replace(' ', "_")),
            FailureKind::Failed => f.write_str("failed"),
            FailureKind::Fatal => f.write_str("fatal"),
            FailureKind::Timeout => f.write_str("timeout"),
            FailureKind::Cancelled => f.write_str("cancelled"),
            FailureKind::EmergencyStopped => f.write_str("emergency_stopped"),
        }
    }
}

impl Serialize for FailureKind {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot_err(kind: ErrorKind) -> SkillError {
        let e = match kind {
            ErrorKind::EmergencyStopped => RobotError::EmergencyStopped {
                robot: "arm".into(),
            },
            ErrorKind::Configuration => RobotError::config("scene.toml", "no pose `home`"),
            ErrorKind::Unsupported => RobotError::unsupported("mock", "camera", None),
            ErrorKind::Timeout => RobotError::Timeout {
                operation: "move_joints".into(),
                waited: Duration::from_secs(1),
                pending: vec!["elbow".into()],
                detail: "elbow did not arrive".into(),
            },
            _ => RobotError::invalid("move_joints target", "wrong length"),
        };
        SkillError::from(e)
    }

    #[test]
    fn estop_and_cancel_are_never_retried() {
        assert!(!SkillError::EmergencyStopped.is_retryable());
        assert!(!SkillError::Cancelled.is_retryable());
        let robot_estop = robot_err(ErrorKind::EmergencyStopped);
        assert!(robot_estop.is_emergency_stop());
        assert!(!robot_estop.is_retryable());
        assert_eq!(robot_estop.kind(), FailureKind::EmergencyStopped);
    }

    #[test]
    fn configuration_unsupported_and_fatal_are_not_retried() {
        assert!(!robot_err(ErrorKind::Configuration).is_retryable());
        assert!(!robot_err(ErrorKind::Unsupported).is_retryable());
        assert!(!SkillError::fatal("no pose `hom`").is_retryable());
    }

    #[test]
    fn the_rest_are_retried() {
        assert!(robot_err(ErrorKind::Timeout).is_retryable());
        assert!(robot_err(ErrorKind::InvalidCommand).is_retryable());
        assert!(SkillError::failed("the gripper holds nothing").is_retryable());
        assert!(
            SkillError::Timeout {
                after: Duration::from_secs(1)
            }
            .is_retryable()
        );
    }

    #[test]
    fn kinds_are_snake_case_strings() {
        assert_eq!(
            robot_err(ErrorKind::InvalidCommand).kind().to_string(),
            "robot.invalid_command"
        );
        assert_eq!(
            robot_err(ErrorKind::Timeout).kind().to_string(),
            "robot.timeout"
        );
        assert_eq!(SkillError::failed("x").kind().to_string(), "failed");
        let json = serde_json::to_string(&SkillError::EmergencyStopped.kind()).unwrap();
        assert_eq!(json, "\"emergency_stopped\"");
    }

    #[test]
    fn messages_carry_the_reason() {
        let e = SkillError::failed("the gripper holds nothing");
        assert_eq!(e.to_string(), "the gripper holds nothing");
        assert!(robot_err(ErrorKind::Timeout).to_string().contains("elbow"));
    }
}
