use armkit::sim::{SimConfig, SimRobot, scene::SceneSpec};
use robot_interface::{GripperCommand, RobotInterface, safety::{SafetyBuilder, SafetyStack}};
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3, Isometry3};
type C = scheduler::arm::ArmContext<SafetyStack<SimRobot>>;
fn rel(ctx: &C) -> String { let s: &SimRobot = ctx.robot.get_ref().get_ref(); let w = s.world(); let p = w.object_pose("scoop").unwrap(); let g = w.gripper_pose().unwrap(); let r = g.inverse() * p; format!("{:.4?} {:.3?}", r.translation.vector.as_slice(), r.rotation.euler_angles()) }
#[tokio::main(flavor = "current_thread", start_paused = true)]
async fn main() {
    let scene = SceneSpec::load("cat_litter").unwrap();
    let sim = SimRobot::from_scene(scene.clone(), &SimConfig { seed: Some(1), ..SimConfig::default() }).unwrap();
    let robot = SafetyBuilder::new(sim).build();
    robot.connect().await.unwrap();
    let ctx = armkit::scenarios::ur5e_context(robot, &scene, perception::Detector::new(vec![])).unwrap();
    let (t, yaw) = { let s: &SimRobot = ctx.robot.get_ref().get_ref(); let w = s.world(); let p = w.object_pose("scoop").unwrap(); (p.translation.vector, p.rotation.euler_angles().2) };
    let post = t + Vector3::new(-0.05 * yaw.cos(), -0.05 * yaw.sin(), 0.0);
    let grip = scheduler::arm::down(Point3::new(post.x, post.y, 0.115), yaw);
    ctx.robot.control_gripper(GripperCommand::Open).await.unwrap();
    ctx.move_to_pose(&(Translation3::new(0.0, 0.0, 0.10) * grip)).await.unwrap();
    ctx.move_linear(&grip).await.unwrap();
    let g = ctx.robot.control_gripper(GripperCommand::Close { force: 40.0 }).await.unwrap();
    println!("closed: {} {} rel {}", g.width, g.holding, rel(&ctx));
    let up = Translation3::new(0.0, 0.0, 0.25) * grip;
    ctx.move_linear(&up).await.unwrap();
    println!("lifted rel {}", rel(&ctx));
    let targets = [
        ("to box", Isometry3::from_parts(Translation3::new(0.55, -0.10, 0.37), up.rotation)),
        ("yaw 1.5", Isometry3::from_parts(Translation3::new(0.55, -0.10, 0.37), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.5) * up.rotation)),
        ("to bin", Isometry3::from_parts(Translation3::new(0.40, 0.40, 0.45), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -2.0) * up.rotation)),
    ];
    for (n, p) in targets {
        let r = ctx.move_linear(&p).await;
        let g = ctx.robot.control_gripper(GripperCommand::Close { force: 40.0 }).await.unwrap();
        println!("{n}: {r:?} holding {} rel {}", g.holding, rel(&ctx));
    }
}
