//! The gripper holds objects by friction alone.

#![allow(clippy::unwrap_used)]

use std::f64::consts::PI;
use std::time::Duration;

use backend_sim::SimRobot;
use nalgebra::{Isometry3, Vector3, Vector6};
use robot_interface::{GripperCommand, MotionOptions, RobotInterface};

/// Distance from the gripper body's frame to the grasp point, along tool z.
const TCP_OFFSET: f64 = 0.115;

fn tcp_pose(r: &SimRobot, q: &[f64]) -> Isometry3<f64> {
    let mut w = r.world();
    w.set_arm_positions(q);
    w.gripper_pose().unwrap() * nalgebra::Translation3::new(0.0, 0.0, TCP_OFFSET)
}

/// Test-only numeric IK (finite-difference damped least squares) for a
/// grasp point at `p` with the tool pointing straight down. It teleports the
/// arm to evaluate poses and leaves it at `seed`.
fn ik_down(r: &SimRobot, p: Vector3<f64>, seed: &[f64]) -> Vec<f64> {
    let mut q = seed.to_vec();
    let err = |pose: &Isometry3<f64>| -> Vector6<f64> {
        let z = pose.rotation * Vector3::z();
        let x = pose.rotation * Vector3::x();
        let rot = z.cross(&-Vector3::z()) + x.cross(&Vector3::y()) * 0.0;
        let e = p - pose.translation.vector;
        Vector6::new(e.x, e.y, e.z, rot.x, rot.y, rot.z)
    };
    for _ in 0..100 {
        let e = err(&tcp_pose(r, &q));
        if e.norm() < 1e-7 {
            break;
        }
        let mut j = nalgebra::Matrix6::zeros();
        for k in 0..6 {
            let mut dq = q.clone();
            dq[k] += 1e-6;
            let d = (err(&tcp_pose(r, &dq)) - e) / 1e-6;
            j.set_column(k, &(-d));
        }
        let jt = j.transpose();
        let step = jt
            * (j * jt + nalgebra::Matrix6::identity() * 1e-6)
                .try_inverse()
                .unwrap()
            * e;
        for k in 0..6 {
            q[k] += step[k].clamp(-0.2, 0.2);
        }
    }
    let mut w = r.world();
    w.set_arm_positions(seed);
    drop(w);
    q
}

#[tokio::test]
async fn a_bowl_held_by_friction_stays_put_through_a_full_speed_base_turn() {
    let r = SimRobot::with_scene("dishwashing").unwrap();
    r.connect().await.unwrap();
    let home = r.get_joint_positions().await.unwrap().into_vec();
    let bowl = r.world().object_pose("bowl_1").unwrap().translation.vector;
    let open = r.control_gripper(GripperCommand::Open).await.unwrap();
    assert!(!open.holding);

    let above = ik_down(&r, bowl + Vector3::new(0.0, 0.0, 0.15), &home);
    let at = ik_down(&r, Vector3::new(bowl.x, bowl.y, 0.028), &above);
    let slow = slow();
    r.move_joints(&r.model().positions(above.clone()).unwrap(), &slow)
        .await
        .unwrap();
    r.move_joints(&r.model().positions(at.clone()).unwrap(), &slow)
        .await
        .unwrap();
    let grip = r
        .control_gripper(GripperCommand::Close { force: 40.0 })
        .await
        .unwrap();
    assert!(
        grip.holding,
        "closing on the bowl should report holding: {grip:?}"
    );
    assert!(grip.width > 0.04, "the jaws stopped on the bowl: {grip:?}");

    let relative = |r: &SimRobot| {
        let w = r.world();
        w.gripper_pose().unwrap().inverse() * w.object_pose("bowl_1").unwrap()
    };
    let before = relative(&r);
    let lift = ik_down(&r, Vector3::new(bowl.x, bowl.y, 0.25), &at);
    r.move_joints(&r.model().positions(lift.clone()).unwrap(), &slow)
        .await
        .unwrap();
    let mut turned = lift.clone();
    turned[0] += PI / 2.0;
    let out = r
        .move_joints(
            &r.model().positions(turned).unwrap(),
            &MotionOptions::full_speed(),
        )
        .await
        .unwrap();
    assert!(out.reached);
    r.step_for(Duration::from_millis(200));
    let after = relative(&r);
    let slip = (after.translation.vector - before.translation.vector).norm();
    assert!(
        slip < 0.005,
        "the bowl slipped {:.1} mm in the gripper",
        slip * 1000.0
    );
    let z = r.world().object_pose("bowl_1").unwrap().translation.z;
    assert!(z > 0.15, "the bowl was lifted off the table (z = {z:.3})");
}

/// Slow motions, for the grasp tests.
fn slow() -> MotionOptions {
    MotionOptions {
        velocity_scale: 0.3,
        acceleration_scale: 0.3,
        ..MotionOptions::default()
    }
}

/// The tabletop scene's arm, connected, with its open gripper lowered
/// around the green cube; returns the robot, the cube's centre and the
/// arm's joints there.
async fn around_the_green_cube() -> (SimRobot, Vector3<f64>, Vec<f64>) {
    let r = SimRobot::with_scene("tabletop").unwrap();
    r.connect().await.unwrap();
    let home = r.get_joint_positions().await.unwrap().into_vec();
    let cube = r
        .world()
        .object_pose("green_cube")
        .unwrap()
        .translation
        .vector;
    r.control_gripper(GripperCommand::Open).await.unwrap();
    let above = ik_down(&r, cube + Vector3::new(0.0, 0.0, 0.15), &home);
    let at = ik_down(&r, Vector3::new(cube.x, cube.y, 0.025), &above);
    for q in [&above, &at] {
        r.move_joints(&r.model().positions(q.clone()).unwrap(), &slow())
            .await
            .unwrap();
    }
    (r, cube, at)
}

#[tokio::test]
async fn a_cube_is_lifted_by_friction() {
    let (r, cube, at) = around_the_green_cube().await;
    let grip = r
        .control_gripper(GripperCommand::Close { force: 40.0 })
        .await
        .unwrap();
    assert!(grip.holding, "{grip:?}");
    let lift = ik_down(&r, Vector3::new(cube.x, cube.y, 0.25), &at);
    r.move_joints(&r.model().positions(lift).unwrap(), &slow())
        .await
        .unwrap();
    let z = r.world().object_pose("green_cube").unwrap().translation.z;
    assert!(z > 0.15, "the cube was lifted (z = {z:.3})");
}

/// The fingers push with the commanded grip force, whatever the object's
/// width: as an electric gripper's current limit sets its force, not how
/// far the jaws are from closed.
#[tokio::test]
async fn a_closed_grip_squeezes_with_the_commanded_force() {
    let (r, _, _) = around_the_green_cube().await;
    for force in [10.0, 25.0, 40.0] {
        let grip = r
            .control_gripper(GripperCommand::Close { force })
            .await
            .unwrap();
        assert!(grip.holding, "{grip:?}");
        r.step_for(Duration::from_millis(200));
        // Both fingers' contact forces on the cube: twice the grip force.
        let (both, total) = r.world().finger_contacts();
        assert!(both);
        assert!(
            (total / 2.0 - force).abs() < 0.2 * force,
            "closed with {force} N, each finger pushes {:.1} N",
            total / 2.0
        );
    }
}
