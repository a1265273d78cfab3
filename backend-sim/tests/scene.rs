//! Scenes: shipped ones load, randomization is seeded, ground truth answers.

#![allow(clippy::unwrap_used)]

use backend_sim::{SceneSpec, SimConfig, SimRobot};

#[test]
fn every_shipped_scene_loads_and_settles() {
    for name in ["tabletop", "dishwashing", "cat_litter"] {
        let r = SimRobot::with_scene(name).unwrap();
        r.step_for(std::time::Duration::from_millis(500));
        let w = r.world();
        assert!(!w.objects().is_empty(), "{name} has objects");
        for o in w.objects() {
            let p = w.object_pose(&o.name).unwrap().translation.vector;
            assert!(
                p.z > -0.01,
                "{name}: `{}` fell through to z = {}",
                o.name,
                p.z
            );
            assert!(
                w.object_speed(&o.name).unwrap() < 0.05,
                "{name}: `{}` still moving",
                o.name
            );
        }
    }
}

#[test]
fn objects_rest_where_the_scene_puts_them() {
    let r = SimRobot::with_scene("cat_litter").unwrap();
    r.step_for(std::time::Duration::from_millis(300));
    let w = r.world();
    for o in w.objects().iter().filter(|o| o.class == "clump") {
        assert_eq!(w.object_location(&o.name), Some("litter_box"), "{}", o.name);
    }
    assert_eq!(w.object_location("scoop"), Some("table"));
}

#[test]
fn randomization_is_seeded_and_stays_in_range() {
    let pose = |seed| {
        let r = SimRobot::new(&SimConfig {
            seed: Some(seed),
            ..SimConfig::default()
        })
        .unwrap();
        let w = r.world();
        let o = w
            .objects()
            .iter()
            .find(|o| o.name == "red_cube")
            .unwrap()
            .clone();
        (
            w.object_pose("red_cube").unwrap().translation.vector,
            o.mass,
            o.friction,
            o.color,
        )
    };
    let a = pose(5);
    assert_eq!(a, pose(5));
    let b = pose(6);
    assert_ne!(a, b);
    // As written: x 0.50 ± 0.05, y 0.15 ± 0.05, mass 0.08..0.12, friction 0.7..1.0.
    for (p, mass, friction, _) in [a, b] {
        assert!(
            (p.x - 0.50).abs() <= 0.05 + 1e-6 && (p.y - 0.15).abs() <= 0.05 + 1e-6,
            "{p:?}"
        );
        assert!((0.08..=0.12).contains(&mass) && (0.7..=1.0).contains(&friction));
    }
}

#[test]
fn a_missing_urdf_is_named() {
    let text = "name = \"t\"\narm = \"missing/arm.urdf\"\n";
    let scene = SceneSpec::parse(text, std::path::Path::new("/tmp/t.toml")).unwrap();
    let err = SimRobot::from_scene(scene, &SimConfig::default()).unwrap_err();
    assert!(err.to_string().contains("missing/arm.urdf"), "{err}");
}

#[test]
fn a_urdf_mesh_that_is_missing_is_named() {
    let dir = std::env::temp_dir().join(format!("armkit-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let urdf = r#"<robot name="r">
      <link name="base_link"><collision><geometry><mesh filename="meshes/base.stl"/></geometry></collision></link>
      <link name="l1"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="j1" type="revolute"><parent link="base_link"/><child link="l1"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="10" velocity="1"/></joint></robot>"#;
    std::fs::write(dir.join("r.urdf"), urdf).unwrap();
    let scene = SceneSpec::parse("name = \"t\"\narm = \"r.urdf\"\n", &dir.join("s.toml")).unwrap();
    let err = SimRobot::from_scene(scene, &SimConfig::default()).unwrap_err();
    assert!(err.to_string().contains("meshes/base.stl"), "{err}");
}

#[tokio::test]
async fn the_fr5_model_loads_holds_its_pose_and_moves() {
    use robot_interface::{MotionOptions, RobotInterface};
    let text = r#"
name = "fr5_table"
arm = "fr5"
home = [0.0, -1.5707963267948966, 1.5707963267948966, -1.5707963267948966, -1.5707963267948966, 0.0]
[[fixture]]
name = "table"
kind = "table"
size = [1.2, 1.4, 0.75]
pose = { xyz = [0.4, 0.0, 0.0] }
"#;
    let scene = SceneSpec::parse(text, std::path::Path::new("fr5.toml")).unwrap();
    let r = SimRobot::from_scene(scene, &SimConfig::default()).unwrap();
    assert_eq!(
        r.model().joint_names(),
        ["j1", "j2", "j3", "j4", "j5", "j6"]
    );
    r.connect().await.unwrap();
    r.step_for(std::time::Duration::from_millis(500));
    let q = r.get_joint_positions().await.unwrap();
    assert!(
        (q[1] + std::f64::consts::FRAC_PI_2).abs() < 2e-3,
        "j2 sagged to {}",
        q[1]
    );
    let mut t = q.clone().into_vec();
    t[0] += 0.4;
    let out = r
        .move_joints(&r.model().positions(t).unwrap(), &MotionOptions::default())
        .await
        .unwrap();
    assert!(out.reached);
}

#[test]
fn mesh_objects_use_the_convex_hull_of_their_obj_file() {
    let dir = std::env::temp_dir().join(format!("armkit-obj-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A 4 cm tetrahedron-like wedge.
    std::fs::write(
        dir.join("wedge.obj"),
        "v 0 0 0\nv 0.04 0 0\nv 0 0.04 0\nv 0 0 0.04\nv 0.04 0.04 0\nf 1 2 3\n",
    )
    .unwrap();
    let text = r#"
name = "mesh"
arm = "ur5e"
[[fixture]]
name = "table"
kind = "table"
size = [1.2, 1.4, 0.75]
pose = { xyz = [0.4, 0.0, 0.0] }
[[object]]
name = "wedge"
shape = { mesh = "wedge.obj" }
mass = 0.05
pose = { xyz = [0.5, 0.3, 0.001] }
"#;
    let scene = SceneSpec::parse(text, &dir.join("mesh.toml")).unwrap();
    let r = SimRobot::from_scene(scene, &SimConfig::default()).unwrap();
    r.step_for(std::time::Duration::from_millis(500));
    let z = r.world().object_pose("wedge").unwrap().translation.z;
    assert!(
        z > -0.005 && z < 0.05,
        "the wedge rests on the table, z = {z}"
    );
    // A missing mesh file is named.
    let bad = text.replace("wedge.obj", "nope.obj");
    let scene = SceneSpec::parse(&bad, &dir.join("mesh.toml")).unwrap();
    let err = SimRobot::from_scene(scene, &SimConfig::default()).unwrap_err();
    assert!(err.to_string().contains("nope.obj"), "{err}");
}

#[test]
fn the_scoop_digs_through_the_litter_bed_and_the_clumps_rest_on_it() {
    let r = SimRobot::with_scene("cat_litter").unwrap();
    let bed_top = 0.05; // box floor 0.01 + bed 0.04, scene file
    {
        let mut w = r.world();
        // The scoop, put down with its blade 3 cm into the bed, beside no clump.
        let inside = nalgebra::Isometry3::translation(0.55, -0.215, bed_top - 0.03);
        assert!(w.set_object_pose("scoop", &inside));
    }
    r.step_for(std::time::Duration::from_millis(300));
    let w = r.world();
    let z = w.object_pose("scoop").unwrap().translation.z;
    // It sinks on through the bed to the box's floor (0.01), not pushed up.
    assert!(
        z < bed_top - 0.03,
        "the scoop was pushed out of the bed: z = {z}"
    );
    assert!(z > 0.005, "the scoop went through the box's floor: z = {z}");
    for o in w.objects().iter().filter(|o| o.class == "clump") {
        let cz = w.object_pose(&o.name).unwrap().translation.z;
        assert!(
            (cz - (bed_top + 0.009)).abs() < 0.003,
            "{} does not rest on the bed: z = {cz}",
            o.name
        );
    }
}

#[test]
fn randomized_objects_never_start_inside_each_other() {
    for seed in 0..20 {
        let r = SimRobot::from_scene(
            SceneSpec::load("cat_litter").unwrap(),
            &SimConfig {
                seed: Some(seed),
                ..SimConfig::default()
            },
        )
        .unwrap();
        let w = r.world();
        let clumps: Vec<_> = w
            .objects()
            .iter()
            .filter(|o| o.class == "clump")
            .map(|o| w.object_pose(&o.name).unwrap().translation.vector)
            .collect();
        for (i, a) in clumps.iter().enumerate() {
            for b in &clumps[i + 1..] {
                // Two 2.6 cm clumps' footprints (radius ~1.7 cm) apart.
                assert!((a - b).xy().norm() > 0.034, "seed {seed}: {a:?} {b:?}");
            }
        }
    }
}
